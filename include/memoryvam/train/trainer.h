#pragma once
// The resumable training loop shared by every stage (autoencoder, Stage 1, Stage 2).
//
//   struct MyTask : mvam::train::TrainTask { ... };        // model, groups, loss of the batch for a step
//   mvam::train::TrainerOptions opts;
//   opts.run_dir = "runs/stage1"; opts.max_steps = 2000; opts.checkpoint_every = 200;
//   auto summary = mvam::train::run_training(task, opts, cfg);
//
// A run folder holds:
//   config.toml                        the resolved config the run was built from
//   metrics.jsonl                      one line per logged step (loss terms, lr, grad norm, samples/s)
//   log.txt                            the run's log
//   checkpoints/step_NNNNNNNN.safetensors   core::save_checkpoint files (weights, optimizer, step, RNG, and the
//                                      task's sampler position in extra_json); the newest `keep_checkpoints` stay
// Starting again in a folder that has checkpoints resumes from the newest one: weights, AdamW moments, step,
// the CPU RNG and the task state are restored, metrics lines past the checkpoint's step are dropped, and the run
// continues to the same losses an uninterrupted run reaches (tested bit-exactly on CPU).
//
// Data-parallel (TrainerOptions::group set): every rank runs this loop on its rows of each global batch
// (core::BatchShard), gradients are averaged over the ranks before the optimizer step, and the ranks agree on the
// loss, the metrics and when to stop; rank 0 alone writes config.toml, metrics.jsonl and checkpoints (which record
// the world size: a resume with another is refused). The run folder must be visible to every rank.
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <torch/nn/module.h>

#include "memoryvam/core/config.h"
#include "memoryvam/dist/process_group.h"
#include "memoryvam/train/optimizer.h"

namespace mvam::train {

/// The loss of one step's batch and what to log about it.
struct StepOutput {
  /// Scalar loss to minimise (with grad).
  at::Tensor loss;
  /// Named values logged to metrics.jsonl (loss terms, accuracies, ...).
  std::map<std::string, double> metrics;
  /// Samples in the batch (for samples/s).
  int64_t samples = 0;
};

/// What a training stage provides to the loop.
class TrainTask {
 public:
  virtual ~TrainTask() = default;
  /// The module whose weights are checkpointed (everything the stage builds, trainable or frozen).
  virtual torch::nn::Module& module() = 0;
  /// Optimizer groups (called once, after any resume has loaded the weights).
  virtual std::vector<ParamGroup> param_groups() = 0;
  /// Draws the batch for `step` (0-based count of steps already taken) and returns its loss.
  virtual StepOutput compute_loss(int64_t step) = 0;
  /// Sampler position and anything else needed to resume, as a JSON object text.
  virtual std::string state_json() const { return "{}"; }
  /// Restores what state_json() wrote.
  virtual void load_state_json(const std::string& json) {}
  /// Called after every optimizer step (e.g. EMA updates); default nothing.
  virtual void after_step(int64_t step) {}
};

struct TrainerOptions {
  /// Output folder (created).
  std::string run_dir;
  /// Stop after this many optimizer steps in total (counting steps before a resume).
  int64_t max_steps = 1000;
  /// Wall-clock budget of this invocation in minutes (0: none). The run checkpoints and stops when it is spent.
  double minutes = 0.0;
  /// Save a checkpoint every N steps (0: only at the end).
  int64_t checkpoint_every = 100;
  /// Log metrics every N steps.
  int64_t log_every = 10;
  /// Checkpoints kept (older ones are deleted).
  int64_t keep_checkpoints = 2;
  /// Checkpoints at multiples of this step are never deleted (0: none), so a learning curve can be evaluated later.
  int64_t keep_every = 0;
  /// Resume from the newest checkpoint in run_dir/checkpoints when there is one.
  bool resume = true;
  /// Label of the progress bar.
  std::string label = "train";
  OptimizerOptions optimizer;
  /// The ranks of a data-parallel run (null: this process alone).
  std::shared_ptr<dist::ProcessGroup> group;
  /// Test hook: called after each step with the step count reached; throwing from it simulates a kill.
  std::function<void(int64_t)> on_step;
};

struct TrainSummary {
  int64_t start_step = 0;  ///< step resumed from (0 for a fresh run)
  int64_t end_step = 0;    ///< steps taken in total
  double last_loss = 0.0;
  double seconds = 0.0;    ///< wall time of this invocation's loop
  double samples_per_second = 0.0;  ///< over all ranks
  /// Share of the loop's wall time this rank spent in collectives (0 alone).
  double comm_share = 0.0;
  std::string last_checkpoint;
  std::vector<double> losses;  ///< loss of every step taken in this invocation, in order
  bool reached_max_steps = false;
};

/// Runs (or resumes) training. Writes config.toml, metrics.jsonl, checkpoints. Throws mvam::Error for a
/// non-finite loss (naming the step) and for a checkpoint that does not fit the task's module.
TrainSummary run_training(TrainTask& task, const TrainerOptions& options, const core::Config& cfg);

/// Path of the newest checkpoint in run_dir/checkpoints, if any.
std::optional<std::string> latest_checkpoint(const std::string& run_dir);

/// Checkpoint file name for a step ("step_00000100.safetensors").
std::string checkpoint_name(int64_t step);

/// What warm_start() did.
struct WarmStartReport {
  std::vector<std::string> loaded;       ///< parameters/buffers copied from the checkpoint
  std::vector<std::string> initialised;  ///< present in the module only: kept as freshly initialised
  std::vector<std::string> ignored;      ///< present in the checkpoint only
};

/// Paper's warm start: copies every tensor of the checkpoint's model whose name and shape match into `module`;
/// module tensors the checkpoint lacks (the new memory parameters) keep their fresh initialisation. A name with
/// a different shape is an error. Optimizer state, step and RNG are not taken.
WarmStartReport warm_start(torch::nn::Module& module, const std::string& checkpoint_path);

}  // namespace mvam::train
