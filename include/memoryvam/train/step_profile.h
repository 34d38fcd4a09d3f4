#pragma once
// Where a training step's time goes (`memoryvam bench train`): a TrainTask's steps timed in three parts — the loss
// (forward, with its data batch), backward, and the optimizer step — and the forward split by the component scopes
// the stage losses open (kScope*, libtorch RecordFunction user scopes: free when nothing listens). Medians over
// the timed steps, after warm-up steps whose one-time allocations would distort them. On a GPU every clock read,
// the scope boundaries included, first waits for the device, so the parts time their kernels, not their launches.
//
//   mvam::train::GroupedOptimizer opt(task.param_groups(), mvam::train::OptimizerOptions::from(cfg, "stage1"));
//   mvam::train::StepProfile p = mvam::train::profile_steps(task, opt, /*steps=*/5);
//   p.forward_ms;  p.components.at(mvam::train::kScopeBackbone);
//
// The steps train: the task's weights move as in a real run.
#include <cstdint>
#include <map>
#include <string>

#include "memoryvam/train/optimizer.h"
#include "memoryvam/train/trainer.h"

namespace mvam::train {

/// Forward-pass components (RECORD_USER_SCOPE names).
inline constexpr const char* kScopeData = "mvam::data";          ///< window sampling, batch assembly, normalisation
inline constexpr const char* kScopeMemory = "mvam::memory";      ///< Recap Compressor, recon decoder, Cue Gate
inline constexpr const char* kScopeBackbone = "mvam::backbone";  ///< video backbone loss / features (or cache)
inline constexpr const char* kScopeDecoder = "mvam::decoder";    ///< Video Former and action head / transformer

struct StepProfile {
  int64_t steps = 0;    ///< timed steps
  int64_t samples = 0;  ///< per step
  /// Medians in milliseconds.
  double forward_ms = 0, backward_ms = 0, optimizer_ms = 0, step_ms = 0;
  /// Median forward milliseconds per component scope; "other" is the forward time outside every scope.
  std::map<std::string, double> components;
  /// FLOPs of one forward (core/op_census.h) and their rate over the median forward time.
  double forward_gflop = 0, forward_gflops = 0;
};

/// Runs warmup + steps optimizer steps of `task` from its step 0 (zero_grad, compute_loss, backward, step) and
/// returns the timed steps' medians. Throws mvam::Error when steps < 1 or warmup < 0.
StepProfile profile_steps(TrainTask& task, GroupedOptimizer& optimizer, int64_t steps, int64_t warmup = 1);

}  // namespace mvam::train
