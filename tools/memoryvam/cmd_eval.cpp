// memoryvam eval: closed-loop rollouts of a trained policy on membench tasks (eval/rollout.h).
#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/core/atomic_file.h"
#include "memoryvam/eval/choice_table.h"
#include "memoryvam/eval/eval_config.h"
#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/rollout_result.h"
#include "memoryvam/eval/success_table.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"

namespace mvam::cli {

namespace {

struct EvalArgs {
  std::string checkpoint, out = "runs/eval", variant, backbone;
  std::vector<std::string> tasks, overrides;
  int64_t episodes = 20, num_envs = 10, videos = 2, seed_base = 1000000;
  bool oracle_stop = false, shuffled_memory = false, compute_ended = false;
};

void run_eval(const EvalArgs& a) {
  std::vector<std::string> overrides = a.overrides;
  if (a.shuffled_memory) overrides.push_back("recap.shuffle_history=true");
  policy::Policy pol = policy::Policy::load(a.checkpoint, overrides);
  // Labels default to what the checkpoint is, so a memoryless policy is never reported as "full".
  const auto& model = *pol.model();
  const std::string variant = !a.variant.empty() ? a.variant
                              : memory::to_string(model.memory_config.variant) + (a.shuffled_memory ? "_shuffled" : "");
  const std::string backbone = a.backbone.empty() ? model.kind : a.backbone;
  const auto tasks = a.tasks.empty() ? sim::task_names() : a.tasks;
  for (const auto& t : tasks) sim::find_task(t);
  core::make_dirs(a.out);
  std::vector<metrics::EpisodeResult> all;
  for (const auto& task : tasks) {
    eval::RolloutOptions ro;
    ro.episodes = a.episodes;
    ro.seed_base = a.seed_base;
    ro.oracle_stop = a.oracle_stop;
    ro.num_envs = a.num_envs;
    ro.compute_ended = a.compute_ended;
    ro.variant = variant;
    ro.backbone = backbone;
    ro.video_dir = a.out + "/videos";
    ro.videos = a.videos;
    const auto eps = eval::run_rollouts(pol, task, ro);
    all.insert(all.end(), eps.begin(), eps.end());
  }
  eval::write_episodes_json(a.out + "/episodes.json", all);
  eval::write_episodes_csv(a.out + "/episodes.csv", all);
  const auto summaries = eval::summarize(all);
  const eval::Table table = eval::task_detail_table(summaries);
  eval::write_table(table, a.out, "results");
  fmt::print("{}\n", eval::to_markdown(table));
  if (const eval::Table choices = eval::choice_table(all); !choices.rows.empty()) {
    eval::write_table(choices, a.out, "choices");
    fmt::print("{}\nchoices: {}/choices.md (.csv, .json)\n", eval::to_markdown(choices), a.out);
  }
  fmt::print("results: {}/results.md (.csv, .json), episodes: {}/episodes.json, videos: {}/videos\n", a.out, a.out,
             a.out);
}

}  // namespace

void add_eval_command(CLI::App& app) {
  auto a = std::make_shared<EvalArgs>();
  auto* cmd = app.add_subcommand("eval", "closed-loop rollouts of a Stage 2 checkpoint on membench tasks");
  cmd->add_option("--checkpoint", a->checkpoint, "Stage 2 checkpoint (.safetensors)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--set", a->overrides,
                  "override a runtime setting of the policy: policy.replan_every, policy.max_steps, policy.batch_threads, "
                  "cue_gate.tau or run.device (repeatable), e.g. --set policy.replan_every=8 --set 'run.device=\"cuda\"'");
  cmd->add_option("--tasks", a->tasks, "tasks (default: all fifteen)")->delimiter(',');
  cmd->add_option("--episodes", a->episodes, "episodes per task (seeds seed-base + i, disjoint from training)")
      ->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--seed-base", a->seed_base,
                  "first evaluation seed; episode i starts from seed-base + i (collection seeds have the top bit set, "
                  "so any seed below 2^62 is unseen in training)")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 62));
  cmd->add_flag("--oracle-stop", a->oracle_stop,
                "the environment alone ends each episode, as soon as its last subgoal counts; the Cue Gate does not stop it "
                "(the base skill, without the stopping decision)");
  cmd->add_flag("--shuffled-memory", a->shuffled_memory,
                "shuffled-memory control: permute the history before compression (memory checkpoints only)");
  cmd->add_flag("--compute-ended", a->compute_ended,
                "reference path: keep computing the policy for ended episodes in lockstep with the running ones "
                "(slower, same results; bench/README.md compares the two)");
  cmd->add_option("--num-envs", a->num_envs, "environments stepped in lockstep")
      ->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--videos", a->videos, "rollout videos per task")->capture_default_str()->check(non_negative_number());
  cmd->add_option("--variant", a->variant, "label for the results (default: the checkpoint's run.variant)");
  cmd->add_option("--backbone", a->backbone, "label for the results (default: the checkpoint's run.backbone)");
  cmd->add_option("--out", a->out, "output folder")->capture_default_str();
  cmd->callback([a] { run_eval(*a); });
}

}  // namespace mvam::cli
