// Every task resets and steps; observations have the documented shapes.
#include <gtest/gtest.h>

#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"

namespace mvam::sim {
namespace {

TEST(SimSmoke, EveryTaskResetsAndSteps) {
  for (const auto& spec : task_registry()) {
    SCOPED_TRACE(spec.name);
    Env env(spec.name, {.resolution = 32});
    Observation o = env.reset(1);
    EXPECT_EQ(o.width, 32);
    EXPECT_EQ(o.agentview_rgb.size(), 32u * 32u * 3u);
    EXPECT_EQ(o.eye_in_hand_rgb.size(), 32u * 32u * 3u);
    EXPECT_EQ(o.joint_states.size(), 7u);
    for (int i = 0; i < 5; ++i) {
      StepResult r = env.step({0, 0, -0.5f, 0, 0, 0, -1});
      EXPECT_FALSE(r.done);
      EXPECT_EQ(r.subgoals_total, spec.goal_length);
    }
    EXPECT_EQ(env.t(), 5);
  }
}

}  // namespace
}  // namespace mvam::sim
