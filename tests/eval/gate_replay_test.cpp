// Cue Gate replay on demonstrations: t* from the recorded progress, traces as long as the (slowed) replay, q read
// at replans only, and the errors for a policy without a gate.
#include "memoryvam/eval/gate_replay.h"

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/sim/task.h"
#include "support/fixture.h"

namespace mvam::eval {
namespace {

// A hand-made demonstration of bowl_plate with random frames; its last subgoal counts after step `done_after`.
data::Episode make_demo(int64_t length, int64_t done_after, uint64_t seed, int64_t image = 64) {
  const auto& task = sim::find_task("bowl_plate");
  auto gen = at::detail::createCPUGenerator(seed);
  data::Episode e;
  e.task = task.name;
  e.instruction = task.instruction;
  e.seed = seed;
  e.success = done_after >= 0;
  e.actions = torch::zeros({length, 7});
  e.agentview_rgb = torch::randint(0, 256, {length, image, image, 3}, gen, torch::kLong).to(torch::kUInt8);
  e.eye_in_hand_rgb = e.agentview_rgb.clone();
  e.ee_pos = torch::randn({length, 3}, gen, torch::kFloat) * 0.1;
  e.ee_ori = torch::zeros({length, 3});
  e.gripper_states = torch::zeros({length, 2});
  e.joint_states = torch::zeros({length, 2});
  e.rewards = torch::zeros({length});
  e.dones = torch::zeros({length}, torch::kUInt8);
  e.subgoal_progress = torch::zeros({length}, torch::kInt);
  if (done_after >= 0) e.subgoal_progress.narrow(0, done_after, length - done_after).fill_(task.goal_length);
  return e;
}

policy::Policy tiny_policy(const std::string& variant, double gate_bias, int64_t replan_every) {
  torch::manual_seed(0);
  core::Config cfg = core::Config::load_preset("tiny");
  cfg.set("run.variant=" + variant);
  cfg.set("policy.replan_every=" + std::to_string(replan_every));
  auto p = policy::Policy::from_config(cfg, {sim::find_task("bowl_plate").instruction});
  if (p.model()->has_memory()) {
    torch::NoGradGuard g;
    p.model()->cue_gate->fc2->bias.fill_(gate_bias);
  }
  return p;
}

TEST(GateReplay, CompletionStepIsTheFrameAfterTheLastSubgoal) {
  EXPECT_EQ(demo_completion_step(make_demo(8, 5, 1)), 6);
  EXPECT_EQ(demo_completion_step(make_demo(8, 0, 1)), 1);
  EXPECT_EQ(demo_completion_step(make_demo(8, -1, 1)), -1);  // never completed
}

TEST(GateReplay, SubgoalStepsFollowTheRecordedProgress) {
  auto d = make_demo(8, -1, 1);
  d.subgoal_progress = torch::tensor({0, 0, 1, 1, 3, 3, 3, 3}, torch::kInt);  // two subgoals counted on one step
  EXPECT_EQ(demo_subgoal_steps(d), (std::vector<int64_t>{3, 5, 5}));
}

TEST(GateReplay, FrameEmbeddingsOnePerFrame) {
  auto policy = tiny_policy("full", 0.0, 2);
  const auto d = make_demo(5, 3, 4);
  const auto x = demo_frame_embeddings(policy, d);
  ASSERT_EQ(x.dim(), 2);
  EXPECT_EQ(x.size(0), 5);
  // The same frames the runtime would embed one by one.
  std::vector<policy::PolicyObservation> one(1);
  one[0].agentview_rgb = d.agentview_rgb[2];
  one[0].proprio = torch::zeros({8});
  const auto img = policy.processor().preprocess(one, {d.instruction}).images;
  EXPECT_TRUE(mvam::test::all_close(x[2], policy.model()->embed_frames(img)[0], 1e-5));
}

TEST(GateReplay, RepeatedFramesStretchTraceAndCompletion) {
  auto policy = tiny_policy("full", /*gate_bias=*/8.0, /*replan_every=*/2);
  const std::vector<data::Episode> demos{make_demo(6, 3, 1), make_demo(9, 6, 2)};
  for (int64_t k : {1, 3}) {
    const auto r = replay_gate(policy, demos, k);
    ASSERT_EQ(r.size(), 2u);
    EXPECT_EQ(r[0].gate_trace.size(), static_cast<size_t>(6 * k));
    EXPECT_EQ(r[1].gate_trace.size(), static_cast<size_t>(9 * k));
    EXPECT_EQ(r[0].completion_step, 4 * k);
    EXPECT_EQ(r[1].completion_step, 7 * k);
    EXPECT_EQ(r[1].steps, 9 * k);
    EXPECT_EQ(r[0].subgoals_done, r[0].subgoals_total);
    // A gate biased open reads q ≈ 1 from the first step.
    for (double q : r[1].gate_trace) EXPECT_GT(q, 0.9);
  }
}

TEST(GateReplay, QHoldsBetweenReplans) {
  auto policy = tiny_policy("full", /*gate_bias=*/0.0, /*replan_every=*/3);
  const auto r = replay_gate(policy, {make_demo(7, 4, 3)}, 1);
  const auto& q = r[0].gate_trace;
  ASSERT_EQ(q.size(), 7u);
  EXPECT_EQ(q[1], q[0]);
  EXPECT_EQ(q[2], q[0]);
  EXPECT_EQ(q[4], q[3]);
  EXPECT_NE(q[3], q[0]);  // new frames, new memory: q moves at the replan
}

TEST(GateReplay, RejectsPoliciesWithoutAGateAndBadArguments) {
  auto none = tiny_policy("none", 0.0, 2);
  EXPECT_THROW(replay_gate(none, {make_demo(4, 2, 1)}, 1), Error);
  auto full = tiny_policy("full", 0.0, 2);
  EXPECT_THROW(replay_gate(full, std::vector<data::Episode>{}, 1), Error);
  EXPECT_THROW(replay_gate(full, {make_demo(4, 2, 1)}, 0), Error);
}

}  // namespace
}  // namespace mvam::eval
