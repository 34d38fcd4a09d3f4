// Observation aliasing in bowl x3: after the 1st, 2nd and 3rd placement the agent view looks the same, yet the
// correct next action differs (pick again vs. stop): only memory of the count disambiguates.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"

namespace mvam::sim {
namespace {

double mean_abs_diff(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += std::abs(int(a[i]) - int(b[i]));
  return s / a.size();
}

TEST(SimAliasing, BowlX3FramesRepeatWhileNextActionsDiffer) {
  EnvOptions o;
  o.resolution = 128;
  o.render_eye_in_hand = false;
  o.success_hold_steps = 25;  // keep going after the last placement to see the expert's next move
  Env env("bowl_x3", o);
  auto expert = make_expert("bowl_x3");
  Observation obs = env.reset(3);
  // For k = 1, 2, 3: the frame when the gripper is back at transport height, open, after the k-th placement, and
  // the first decisive action (a component of magnitude >= 0.5) the expert takes from there.
  std::vector<std::vector<uint8_t>> frames;
  std::vector<Action> next;
  std::vector<uint8_t> lifted;  // a frame with the bowl in the air, for scale
  bool waiting_for_action = false;
  int done = 0;
  StepResult r;
  while (!env.done()) {
    const Action a = expert->act(env);
    if (waiting_for_action && (std::abs(a[0]) >= 0.5f || std::abs(a[1]) >= 0.5f || std::abs(a[2]) >= 0.5f)) {
      next.push_back(a);
      waiting_for_action = false;
    }
    r = env.step(a);
    if (lifted.empty() && r.obs.ee_pos[2] > 0.14 && r.obs.gripper_states[0] < 0.05 && r.subgoals_done == 0)
      lifted = r.obs.agentview_rgb;
    if (r.subgoals_done > done && r.obs.ee_pos[2] > 0.14 && r.obs.gripper_states[0] > 0.05) {
      done = r.subgoals_done;
      frames.push_back(r.obs.agentview_rgb);
      waiting_for_action = true;
    }
  }
  ASSERT_TRUE(r.success) << r.end_reason;
  ASSERT_EQ(frames.size(), 3u);
  ASSERT_EQ(next.size(), 3u);
  ASSERT_FALSE(lifted.empty());
  const double d12 = mean_abs_diff(frames[0], frames[1]);
  const double d23 = mean_abs_diff(frames[1], frames[2]);
  const double d_lift = mean_abs_diff(frames[1], lifted);
  std::printf("[aliasing] mean |diff| (0..255): after 1st vs 2nd %.3f, 2nd vs 3rd %.3f, vs bowl lifted %.3f\n", d12, d23,
              d_lift);
  EXPECT_LT(d12, 0.5);
  EXPECT_LT(d23, 0.5);
  EXPECT_GT(d_lift, 4 * std::max(d12, d23));
  // After the 1st and 2nd placement the expert goes down for the bowl again; after the 3rd it heads home (up).
  EXPECT_LT(next[0][2], -0.5f);
  EXPECT_LT(next[1][2], -0.5f);
  EXPECT_GT(next[2][2], 0.0f);
}

}  // namespace
}  // namespace mvam::sim
