#pragma once
// Closed-loop evaluation: many membench environments in lockstep, one batched policy call per control step.
//
//   auto policy = mvam::policy::Policy::load("runs/small/stage2_full/checkpoints/step_00001000.safetensors");
//   mvam::eval::RolloutOptions opts;
//   opts.episodes = 20; opts.variant = "full"; opts.backbone = "unet"; opts.video_dir = "runs/small/eval/videos";
//   std::vector<mvam::metrics::EpisodeResult> r = mvam::eval::run_rollouts(policy, "bowl_x3", opts);
//
// Episode i starts from seed seed_base + i (eval.seed_base, default 1 000 000; collection derives its seeds by
// hashing, see eval/demonstrations.h). An episode ends when the Cue Gate fires (q ≥ τ), at the task horizon t_max, or when the
// environment fails it (overshoot, wrong choice); with oracle_stop the environment alone ends it, as soon as the
// last subgoal counts. Its success is the environment's verdict at that moment.
// Each environment's memory is kept apart by the policy (Policy::reset(B)). Environments render at the policy's
// image size.
#include <cstdint>
#include <string>
#include <vector>

#include "memoryvam/metrics/episode_result.h"
#include "memoryvam/policy/policy.h"

namespace mvam::sim {
struct Observation;
}
namespace mvam::train {
struct GateRollouts;
}

namespace mvam::eval {

struct RolloutOptions {
  int64_t episodes = 20;
  /// Episode i starts from seed seed_base + i (EvalOptions::seed_base).
  int64_t seed_base = 1000000;
  /// Environments stepped in lockstep per batch (0 = all episodes at once).
  int64_t num_envs = 0;
  /// Step limit; 0 = the task's horizon.
  int64_t max_steps = 0;
  /// Oracle stop: the environment ends an episode as soon as its last subgoal counts, and the Cue Gate's q is
  /// recorded but never stops it (the base skill, without the stopping decision).
  bool oracle_stop = false;
  /// false: the Cue Gate's q is recorded but never ends an episode, and the environment does not end it at
  /// completion either (rollouts for refining the gate, train/gate_refine.h: they run to t_max or failure).
  bool gate_stops = true;
  /// Labels written into every EpisodeResult.
  std::string variant = "full", backbone = "unet";
  /// Write the agent-view video (MP4) of the first `videos` episodes here ("" = none).
  std::string video_dir;
  int64_t videos = 2;
  /// Reference path (tests): keep computing the policy for episodes that have ended, in lockstep with the running
  /// ones, as the batches did before ended episodes stopped costing compute (policy::ActionChunker).
  bool compute_ended = false;
};

/// The policy's view of a simulator observation: agentview [H, W, 3] uint8 and proprio
/// [ee_pos(3), ee_ori(3), gripper_states(2)] float.
policy::PolicyObservation to_policy_observation(const sim::Observation& obs);

/// Runs `options.episodes` closed-loop episodes of `task` and returns one result per episode, in seed order.
/// When `frames` is given it receives each episode's agent-view frames [T + 1, H, W, 3] uint8 (for the stop ratio).
/// When `gate` is given it receives, at every replan of a running episode, the Cue Gate's inputs and whether the
/// task was complete at that moment, plus one GateEpisode per episode (the policy must have memory).
std::vector<metrics::EpisodeResult> run_rollouts(policy::Policy& policy, const std::string& task,
                                                 const RolloutOptions& options,
                                                 std::vector<at::Tensor>* frames = nullptr,
                                                 train::GateRollouts* gate = nullptr);

/// Seeds of the gate-refinement rollouts start here: above every evaluation seed (< 2^62), below every collection
/// seed (bit 63 set), so the three sets are disjoint by construction.
inline constexpr int64_t kGateRolloutSeedBase = int64_t{1} << 62;

}  // namespace mvam::eval
