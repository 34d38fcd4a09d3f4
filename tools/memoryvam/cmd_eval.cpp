// memoryvam eval: closed-loop rollouts of a trained policy on membench tasks (eval/rollout.h).
#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/core/atomic_file.h"
#include "memoryvam/eval/eval_config.h"
#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/success_table.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"

namespace mvam::cli {

namespace {

struct EvalArgs {
  std::string checkpoint, out = "runs/eval", variant = "full", backbone = "unet";
  std::vector<std::string> tasks, overrides;
  int64_t episodes = 20, num_envs = 10, videos = 2;
};

void run_eval(const EvalArgs& a) {
  policy::Policy pol = policy::Policy::load(a.checkpoint, a.overrides);
  const auto tasks = a.tasks.empty() ? sim::task_names() : a.tasks;
  for (const auto& t : tasks) sim::find_task(t);
  core::make_dirs(a.out);
  std::vector<eval::EpisodeResult> all;
  for (const auto& task : tasks) {
    eval::RolloutOptions ro;
    ro.episodes = a.episodes;
    ro.num_envs = a.num_envs;
    ro.variant = a.variant;
    ro.backbone = a.backbone;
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
  fmt::print("{}\nresults: {}/results.md (.csv, .json), episodes: {}/episodes.json, videos: {}/videos\n",
             eval::to_markdown(table), a.out, a.out, a.out);
}

}  // namespace

void add_eval_command(CLI::App& app) {
  auto a = std::make_shared<EvalArgs>();
  auto* cmd = app.add_subcommand("eval", "closed-loop rollouts of a Stage 2 checkpoint on membench tasks");
  cmd->add_option("--checkpoint", a->checkpoint, "Stage 2 checkpoint (.safetensors)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--set", a->overrides,
                  "override a runtime setting of the policy: policy.replan_every, policy.max_steps or cue_gate.tau "
                  "(repeatable), e.g. --set policy.replan_every=8");
  cmd->add_option("--tasks", a->tasks, "tasks (default: all fifteen)")->delimiter(',');
  cmd->add_option("--episodes", a->episodes, "episodes per task (seeds from eval.seed_base, disjoint from training)")
      ->capture_default_str();
  cmd->add_option("--num-envs", a->num_envs, "environments stepped in lockstep")->capture_default_str();
  cmd->add_option("--videos", a->videos, "rollout videos per task")->capture_default_str();
  cmd->add_option("--variant", a->variant, "label for the results")->capture_default_str();
  cmd->add_option("--backbone", a->backbone, "label for the results")->capture_default_str();
  cmd->add_option("--out", a->out, "output folder")->capture_default_str();
  cmd->callback([a] { run_eval(*a); });
}

}  // namespace mvam::cli
