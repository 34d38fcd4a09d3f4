#pragma once
// `memoryvam demo` on trained checkpoints (models/membench/): the memory effect measured in minutes, without
// training. The memoryless and the full policy, and the full policy reading a shuffled history (the control that
// tells "reads the history" from "stops on the current frame"), are rolled out on the memory tasks from the same
// fresh seeds; both policies are also run on one ×1 task with the oracle stop (the base skill).
//
//   auto plan = mvam::eval::CheckpointDemoPlan::from(cfg);   // [demo] checkpoints, tasks, base_task, ...
//   auto r = mvam::eval::run_checkpoint_demo(plan);          // r.report_path = <out_dir>/checkpoints/report.md
//
// Output folder: report.md, success.{md,csv,json} (success % with its 95 % Wilson interval per cell),
// base_skill.{md,csv,json}, episodes_<setting>.json, gate_<task>.png (the full model's q over one episode with t*
// and τ marked), videos/<task>_<backbone>_<setting>_seed<S>.mp4 (the same seed for every setting).
#include <cstdint>
#include <string>
#include <vector>

#include "memoryvam/core/config.h"

namespace mvam::eval {

struct CheckpointDemoPlan {
  std::string full_checkpoint, none_checkpoint;
  std::string out_dir;
  /// Memory tasks: none vs full vs full with shuffled memory.
  std::vector<std::string> tasks;
  /// The ×1 task of the oracle-stop base skill ("" = skip).
  std::string base_task;
  int64_t episodes = 20;
  int64_t seed_base = 1000000;
  int64_t num_envs = 10;

  /// From [demo]: checkpoints (a folder holding full.safetensors and none.safetensors), tasks, base_task,
  /// checkpoint_episodes, out_dir (results go to <out_dir>/checkpoints), and [eval] seed_base / num_envs. Throws mvam::Error naming a missing checkpoint and
  /// the command that trains from scratch instead.
  static CheckpointDemoPlan from(const core::Config& cfg);
};

struct CheckpointDemoResult {
  std::string report_path;
  /// The success table (Markdown) and the base-skill table, printed at the end.
  std::string summary_markdown;
  double wall_seconds = 0.0;
};

CheckpointDemoResult run_checkpoint_demo(const CheckpointDemoPlan& plan);

}  // namespace mvam::eval
