// Closed-loop rollouts (eval/rollout.h) on the shipped full checkpoint: the gate-refinement recording sees every
// replan of every running episode, and the recorded inputs give back the q the rollout traced.
#include "memoryvam/eval/rollout.h"

#include <filesystem>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/policy/policy.h"
#include "memoryvam/train/gate_refine.h"

namespace {

TEST(Rollouts, GateRecordingHoldsEveryReplanAndReproducesTheTracedQ) {
  const std::string path = std::string(MVAM_SOURCE_DIR) + "/models/membench/full.safetensors";
  ASSERT_TRUE(std::filesystem::is_regular_file(path)) << path;
  mvam::policy::Policy policy = mvam::policy::Policy::load(path);
  mvam::eval::RolloutOptions o;
  o.episodes = 2;
  o.max_steps = 12;
  o.gate_stops = false;
  o.seed_base = mvam::eval::kGateRolloutSeedBase;
  mvam::train::GateRollouts data;
  const auto results = mvam::eval::run_rollouts(policy, "bowl_plate", o, nullptr, &data);
  ASSERT_EQ(results.size(), 2u);
  ASSERT_EQ(data.episodes.size(), 2u);
  const int64_t every = policy.config().replan_every;
  ASSERT_EQ(data.size(), 2 * ((12 + every - 1) / every));  // both run to t_max: the gate never stops them
  for (const auto& r : results) EXPECT_EQ(r.end_reason, mvam::eval::EndReason::kTMax);
  auto& gate = policy.model()->cue_gate;
  int64_t row_of_episode[2] = {0, 0};
  for (int64_t i = 0; i < data.size(); ++i) {
    const int64_t e = data.episode[i];
    EXPECT_EQ(data.episodes[e].seed, results[e].seed);
    EXPECT_FALSE(data.complete[i]);  // 12 steps cannot finish bowl_plate
    torch::NoGradGuard no_grad;
    const double q = gate(data.vis[i].unsqueeze(0), data.memory[i].unsqueeze(0), data.lang[i].unsqueeze(0),
                          data.memory_mask[i].unsqueeze(0)).prob.item<double>();
    // Replan j of an episode happened at step j·every, where the trace holds the q of that replan.
    EXPECT_NEAR(q, results[e].gate_trace.at(row_of_episode[e]++ * every), 1e-5);
  }
}

}  // namespace
