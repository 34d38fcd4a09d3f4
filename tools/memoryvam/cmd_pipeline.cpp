// memoryvam demo / reproduce: the paper's experiments end to end (eval/pipeline.h); demo is the README's main job.
#include <cstdio>

#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/dist/launcher.h"
#include "memoryvam/eval/checkpoint_demo.h"
#include "memoryvam/eval/pipeline.h"
#include "memoryvam/eval/report.h"

namespace mvam::cli {

namespace {

struct PipelineArgs {
  PresetOptions preset;
  std::vector<std::string> tasks;
  std::string out;
  std::string lane;
  bool train = false;
};

// demo without --train: evaluate the shipped checkpoints ([demo] checkpoints) instead of training.
void run_checkpoint_demo(const PipelineArgs& args) {
  core::Config cfg = args.preset.resolve();
  eval::CheckpointDemoPlan plan = eval::CheckpointDemoPlan::from(cfg);
  if (!args.out.empty()) plan.out_dir = args.out;
  if (!args.tasks.empty()) plan.tasks = args.tasks;
  const auto r = eval::run_checkpoint_demo(plan);
  fmt::print("\n{}\n", r.summary_markdown);
  fmt::print("demo finished in {}; report: {}\n", eval::format_duration(r.wall_seconds), r.report_path);
}

void add_pipeline_command(CLI::App& app, const std::string& name, const std::string& help) {
  auto args = std::make_shared<PipelineArgs>();
  auto* cmd = app.add_subcommand(name, help);
  args->preset.add_to(cmd);
  cmd->add_option("--tasks", args->tasks, "tasks to run (default: the preset's [" + name + "] tasks)");
  cmd->add_option("--out", args->out, "run folder (default: the preset's [" + name + "] out_dir); rerun to resume");
  // Internal: a side-by-side run (eval/pipeline.h) reruns itself once per lane with --lane lane<n>.
  cmd->add_option("--lane", args->lane, "run as one lane of a side-by-side run: claim phases until none is left")
      ->group("");
  if (name == "demo")
    cmd->add_flag("--train", args->train,
                  "train from scratch (collect, autoencoder, Stage 1, Stage 2, evaluate) instead of evaluating the "
                  "trained checkpoints in [demo] checkpoints");
  cmd->callback([args, name] {
    if (name == "demo" && !args->train) return run_checkpoint_demo(*args);
    core::Config cfg = args->preset.resolve();
    eval::PipelinePlan plan = eval::PipelinePlan::from(cfg, name);
    if (!args->out.empty()) plan.out_dir = args->out;
    if (!args->tasks.empty()) {
      cfg.set(name + ".tasks=[" + [&] {
        std::string s;
        for (const auto& t : args->tasks) s += (s.empty() ? "\"" : ", \"") + t + "\"";
        return s;
      }() + "]", /*allow_new=*/true);
      plan = eval::PipelinePlan::from(cfg, name);
      if (!args->out.empty()) plan.out_dir = args->out;
    }
    plan.lane = args->lane;
    plan.lane_command = dist::this_process_arguments();
    const auto r = eval::run_pipeline(cfg, plan);
    if (!plan.lane.empty()) return fmt::print("lane {} finished in {}\n", plan.lane, eval::format_duration(r.wall_seconds));
    fmt::print("\n{}\n", r.summary_markdown);
    fmt::print("{} finished in {}; report: {}\n", name, eval::format_duration(r.wall_seconds), r.report_path);
  });
}

}  // namespace

void add_demo_command(CLI::App& app) {
  add_pipeline_command(app, "demo",
                       "the memory effect: the trained checkpoints (full, none, shuffled memory) on 3 memory tasks; "
                       "--train: a short reproduce from scratch instead");
}

void add_reproduce_command(CLI::App& app) {
  add_pipeline_command(app, "reproduce",
                       "collect, train (autoencoder, Stage 1, Stage 2 for every variant and backbone), evaluate, report");
}

}  // namespace mvam::cli
