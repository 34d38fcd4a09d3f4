#pragma once
// The paper's experiments end to end: collect → autoencoder → embedding cache → Stage 1 (memoryless warm start,
// then memory) → Stage 2 for every variant → closed-loop evaluation → one report folder.
//
//   auto cfg = mvam::core::Config::load_preset("small");
//   auto plan = mvam::eval::PipelinePlan::from(cfg, "demo");          // or "reproduce"
//   auto r = mvam::eval::run_pipeline(cfg, plan);                    // r.report_path = <out>/report/report.md
//
// Run folder (<out>):
//   data/<task>.hdf5 (+ .embeddings.safetensors)    demonstrations and their embedding caches
//   heldout/<task>.hdf5                              held-out demonstrations for video prediction
//   autoencoder/                                     the frozen image autoencoder
//   stage1_<backbone>[_norecon]/{memoryless,memory}  Stage 1 runs (resumable trainer folders)
//   stage1_<backbone>_none/memoryless                with equal_compute: the "none" variant's longer memoryless run
//   stage2_<backbone>_<variant>/                     Stage 2 runs; their last checkpoint is the policy
//   eval/<backbone>_<variant>/<task>.json            rollout results, one file per task (videos/ beside them)
//   report/                                          report.md, tables (md/csv/json), plots, configs, phases.json
// Running again resumes: finished phases (recorded in report/phases.json) are skipped, an interrupted training
// run continues from its newest checkpoint, and evaluation redoes only the tasks without a result file.
//
// Side by side (plan.side_by_side with a lane_command): after the shared phases (collect, autoencoder, embeddings,
// latents) two lanes run the rest, each a process of its own (lane_command + "--lane lane<n>") with one compute
// thread (OMP_NUM_THREADS = OPENBLAS_NUM_THREADS = 1 unless set), its output lines prefixed with "[lane<n>]". A lane
// claims, in report/phases.json, the first phase whose inputs are done, from any backbone (backbones in plan order;
// per backbone its Stage 1 runs, Stage 2 runs, held-out video, evaluations, gate replays), until none is left; a
// failed phase blocks only the phases that read from it. This process supervises the lanes and writes the report
// when both are done. On 2 cores, two such processes train 1.7x as many samples per second as one process with the
// default threads (bench/README.md).
#include <cstdint>
#include <string>
#include <vector>

#include "memoryvam/core/config.h"

namespace mvam::eval {

/// What to run; read from the config's [reproduce] or [demo] section.
struct PipelinePlan {
  std::string name;  ///< "reproduce" or "demo"
  std::string out_dir;
  std::vector<std::string> tasks, variants, backbones;
  int64_t demos_per_task = 20;
  int resolution = 64;
  int64_t eval_episodes = 20;
  /// Also train and evaluate the full model without L_recon (Table 3b).
  bool recon_ablation = false;
  /// Also evaluate the full model with shuffled history (the shuffled-memory control).
  bool shuffled_control = false;
  /// Held-out demonstrations per task (collected with their own seeds) on which the memoryless and the memory
  /// Stage 1 checkpoints are compared for video prediction (eval/video_prediction.h); 0 = skip.
  int64_t heldout_demos = 0;
  /// The "none" variant's backbone continues the memoryless phase for the memory phase's steps too
  /// (stage1_<backbone>_none/), so memoryless and memory models get equal Stage 1 compute.
  bool equal_compute = false;
  /// Config overrides applied before anything is built ("stage1.max_steps=200", ...).
  std::vector<std::string> overrides;
  /// Run the phases after the shared ones in two lanes side by side (needs lane_command).
  bool side_by_side = false;
  /// The command line that reruns this invocation (run as /proc/self/exe: this program; argv[0] is only its name); a
  /// lane runs it with "--lane <name>" appended. Empty: the backbones run one after another in this process.
  std::vector<std::string> lane_command;
  /// Set in a lane (its name): this process claims phases after the shared ones (which are done) until none is left,
  /// and writes no report.
  std::string lane;
  /// Reads [<section>]: out_dir, tasks, variants, backbones, demos_per_task, resolution, eval_episodes,
  /// recon_ablation, shuffled_control, heldout_demos, equal_compute, side_by_side, overrides. Validates task,
  /// variant and backbone names.
  static PipelinePlan from(const core::Config& cfg, const std::string& section);
};

struct PipelineResult {
  /// Empty in a lane (the parent writes the report).
  std::string report_path;
  /// The main success table (Markdown) printed at the end.
  std::string summary_markdown;
  double wall_seconds = 0.0;
};

/// Runs (or resumes) every phase of `plan`. Throws mvam::Error on bad input; a phase that fails is recorded as
/// "failed" in phases.json before the error propagates.
PipelineResult run_pipeline(const core::Config& cfg, const PipelinePlan& plan);

}  // namespace mvam::eval
