// memoryvam train gate: refine the Cue Gate of a Stage 2 checkpoint on the policy's own rollouts
// (train/gate_refine.h); writes a checkpoint with only the gate's weights and cue_gate.tau changed.
#include <filesystem>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/error.h"
#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"
#include "memoryvam/train/gate_refine.h"

namespace mvam::cli {

namespace {

struct Args {
  std::string checkpoint, out, rollouts;
  std::vector<std::string> tasks;
  int64_t episodes = 100, num_envs = 25, seed_base = eval::kGateRolloutSeedBase;
  train::GateRefineOptions refine;
};

eval::Table score_table(const train::GateRefineResult& r, double tau_before) {
  eval::Table t;
  t.title = "Cue Gate refined on rollouts: success on held-out rollouts (%)";
  t.columns = {"task", "held-out episodes", fmt::format("before (τ = {:.2f})", tau_before),
               fmt::format("after (τ = {:.2f})", r.tau)};
  for (const auto& s : r.tasks)
    t.rows.push_back({eval::Cell::text(s.task), eval::Cell::integer(s.val_episodes),
                      eval::Cell::number(100 * s.success_before), eval::Cell::number(100 * s.success_after)});
  t.notes.push_back(fmt::format(
      "Success the gate's first firing would give on the held-out rollouts (the policy's actions do not depend on the "
      "gate, so this is what an evaluation on those seeds gives). {} training rows ({} complete), {} held-out rows; "
      "validation BCE {:.4f} before, {:.4f} after (best at step {}).",
      r.train_rows, r.positives, r.val_rows, r.val_loss_before, r.val_loss_after, r.best_step));
  return t;
}

void run(const Args& a) {
  a.refine.validate();
  if (a.episodes < 5) throw Error("train gate: --episodes must be at least 5 per task, got " + std::to_string(a.episodes));
  for (const auto& t : a.tasks) sim::find_task(t);
  policy::Policy pol = policy::Policy::load(a.checkpoint);
  auto& model = *pol.model();
  if (!model.cue_gate)
    throw Error(a.checkpoint + " has no Cue Gate (a memoryless checkpoint); train gate needs a memory variant");
  const double tau_before = pol.config().tau;

  train::GateRollouts data;
  const std::string source = std::filesystem::weakly_canonical(a.checkpoint).string();
  if (!a.rollouts.empty()) {
    data = train::load_gate_rollouts(a.rollouts);
    if (data.source != source)
      throw Error(a.rollouts + " was recorded with " + data.source + ", not " + source +
                  "; the gate's inputs depend on the checkpoint, so run without --rollouts");
  } else {
    data.source = source;
    for (const auto& task : a.tasks) {
      eval::RolloutOptions ro;
      ro.episodes = a.episodes;
      ro.num_envs = a.num_envs;
      ro.seed_base = a.seed_base;
      ro.gate_stops = false;
      ro.backbone = model.kind;
      ro.videos = 0;
      eval::run_rollouts(pol, task, ro, nullptr, &data);
    }
  }
  // The folder is made only once the inputs have passed; the rollouts are kept even if the refinement then fails.
  core::make_dirs(a.out);
  if (a.rollouts.empty()) train::save_gate_rollouts(a.out + "/rollouts.safetensors", data);
  const train::GateRefineResult r = train::refine_cue_gate(model.cue_gate, data, tau_before, a.refine);

  // The source checkpoint's config and metadata, with the chosen τ and where the gate came from.
  core::CheckpointInfo info = core::read_checkpoint_info(a.checkpoint);
  core::Config cfg = core::Config::from_string(info.config_toml, a.checkpoint);
  cfg.set(fmt::format("cue_gate.tau={}", r.tau));
  info.config_toml = cfg.to_toml();
  auto extra = nlohmann::json::parse(info.extra_json, nullptr, /*allow_exceptions=*/false);
  if (!extra.is_object()) extra = nlohmann::json::object();
  extra["gate_refined"] = {{"from", a.checkpoint},     {"tasks", a.tasks},         {"rollouts", a.rollouts},
                           {"episodes_per_task", a.episodes}, {"seed_base", a.seed_base}, {"steps", a.refine.steps},
                           {"best_step", r.best_step},     {"tau_before", tau_before}, {"tau", r.tau}};
  info.extra_json = extra.dump();

  const std::string ckpt = a.out + "/checkpoint.safetensors";
  core::save_checkpoint(ckpt, model, nullptr, info);
  std::string lines;
  for (const auto& l : r.log)
    lines += nlohmann::json{{"step", l.step}, {"train_bce", l.train_loss}, {"val_bce", l.val_loss}}.dump() + "\n";
  core::write_file_atomic(a.out + "/metrics.jsonl", lines);
  const eval::Table t = score_table(r, tau_before);
  eval::write_table(t, a.out, "gate_refine");
  fmt::print("{}\ncheckpoint: {}\nresults: {}/gate_refine.md (.csv, .json), metrics: {}/metrics.jsonl\n",
             eval::to_markdown(t), ckpt, a.out, a.out);
}

}  // namespace

void add_train_gate_command(CLI::App& app) {
  auto a = std::make_shared<Args>();
  CLI::App* train = app.get_subcommand("train");
  auto* cmd = train->add_subcommand("gate", "refine the Cue Gate of a Stage 2 checkpoint on the policy's own rollouts");
  cmd->add_option("--checkpoint", a->checkpoint, "Stage 2 checkpoint with memory (.safetensors)")
      ->required()->check(CLI::ExistingFile);
  auto* tasks = cmd->add_option("--tasks", a->tasks, "tasks to roll out (comma-separated)")->delimiter(',');
  cmd->add_option("--rollouts", a->rollouts, "reuse the rollouts.safetensors of an earlier run instead of new rollouts")
      ->check(CLI::ExistingFile)->excludes(tasks);
  cmd->add_option("--out", a->out, "output folder (checkpoint.safetensors, gate_refine.md, metrics.jsonl)")->required();
  cmd->add_option("--episodes", a->episodes, "rollouts per task (every 5th is held out)")->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--num-envs", a->num_envs, "environments in lockstep")->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--seed-base", a->seed_base, "first rollout seed (default 2^62: disjoint from eval and collection)")
      ->capture_default_str()->check(CLI::Range(eval::kGateRolloutSeedBase, int64_t{0x7fffffff00000000}));
  cmd->add_option("--steps", a->refine.steps, "gate training steps")->capture_default_str()->check(positive_number());
  cmd->add_option("--batch-size", a->refine.batch_size, "rows per step")->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--lr", a->refine.lr, "Adam learning rate")->capture_default_str()->check(positive_number());
  cmd->add_option("--val-fraction", a->refine.val_fraction, "share of episodes held out")->capture_default_str();
  cmd->callback([a] {
    if (a->tasks.empty() && a->rollouts.empty()) throw Error("train gate: give --tasks (new rollouts) or --rollouts FILE");
    run(*a);
  });
}

}  // namespace mvam::cli
