#pragma once
// Action chunking for closed-loop control: the policy plans H_a actions, the robot executes one per step, and
// the policy replans every n steps; the episode ends when the Cue Gate fires (q ≥ τ) or at t_max.
//
//   ActionChunker chunker(policy, /*num_envs=*/4);
//   chunker.reset();
//   while (!chunker.all_done()) {
//     auto step = chunker.step(observations, instructions);   // step.actions [B, 7]
//     ... send step.actions[b] to env b where !step.done[b] ...
//   }
//
// Between replans each frame is still appended to the memory (Policy::observe_batch), so G sees every step.
// q is computed when replanning (it needs the backbone's features). An environment whose episode has stopped (the
// gate, t_max, or end() when the environment itself ended it) costs no more compute: step() still takes every
// environment's observation but plans for the running ones only (Policy::keep_rows), and a stopped environment's
// rows of the outputs keep their last values. compute_stopped(true) is the reference path that keeps feeding them.
#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "memoryvam/policy/policy.h"

namespace mvam::policy {

/// kEnded: the environment ended the episode itself (ActionChunker::end), e.g. on failure.
enum class StopReason { kRunning, kGate, kMaxSteps, kEnded };
std::string to_string(StopReason reason);

struct ChunkStep {
  /// actions [B, 7] to execute now (robot units).
  at::Tensor actions;
  /// Latest q per environment [B].
  at::Tensor completion;
  /// Per environment: why it stopped (kRunning while it goes on). Set on the step where it stops.
  std::vector<StopReason> reason;
  /// Whether this step ran the full policy (a new chunk) or only observed.
  bool replanned = false;
  /// The Cue Gate's inputs of the replan (defined only when replanned and the variant has memory), [B, ...] with
  /// zeros in the rows of environments that had already stopped.
  GateInputs gate_inputs;
  StageTiming timing;
};

class ActionChunker {
 public:
  /// `max_steps` ≤ 0 takes policy.config().max_steps; `replan_every` ≤ 0 takes policy.config().replan_every.
  /// With `gate_stops` false the Cue Gate's q is recorded but never ends an episode (an oracle decides instead).
  ActionChunker(Policy& policy, int64_t num_envs = 1, int64_t max_steps = 0, int64_t replan_every = 0,
                bool gate_stops = true);

  /// New episodes for every environment (resets the policy to num_envs).
  void reset();
  /// One control step for all environments. The action returned at step t of an environment is
  /// chunk[t − t_plan] of its latest chunk.
  ChunkStep step(const std::vector<PolicyObservation>& observations, const std::vector<std::string>& instructions);

  /// The environment ended this episode itself: the policy stops computing for it from the next step on.
  void end(int64_t env);
  /// Reference path (tests): keep computing stopped environments in lockstep, as if they were still running.
  void compute_stopped(bool on) { compute_stopped_ = on; }
  bool done(int64_t env) const { return reasons_.at(env) != StopReason::kRunning; }
  bool all_done() const;
  StopReason reason(int64_t env) const { return reasons_.at(env); }
  int64_t steps() const { return t_; }
  int64_t num_envs() const { return num_envs_; }
  /// q per control step of one environment (repeated between replans).
  const std::vector<double>& gate_trace(int64_t env) const { return traces_.at(env); }

 private:
  Policy& policy_;
  int64_t num_envs_, max_steps_, replan_every_;
  bool gate_stops_ = true, compute_stopped_ = false;
  int64_t t_ = 0, since_plan_ = 0;
  at::Tensor chunk_;       // [B, H_a, 7]
  at::Tensor completion_;  // [B]
  std::vector<StopReason> reasons_;
  std::vector<std::vector<double>> traces_;
};

}  // namespace mvam::policy
