// The trained checkpoints that `memoryvam demo` evaluates (models/membench/): they load with today's code and drive
// a short episode, so a change of format or architecture cannot silently break them.
#include <filesystem>

#include <torch/torch.h>

#include "memoryvam/eval/rollout.h"
#include "memoryvam/policy/policy.h"
#include "support/fixture.h"

namespace {

namespace fs = std::filesystem;

void expect_short_episode(const std::string& file, bool memory) {
  const std::string path = std::string(MVAM_SOURCE_DIR) + "/models/membench/" + file;
  ASSERT_TRUE(fs::is_regular_file(path)) << path << " is missing (made by the commands in models/membench/README.md)";
  mvam::policy::Policy policy = mvam::policy::Policy::load(path);
  EXPECT_EQ(policy.model()->has_memory(), memory);
  mvam::eval::RolloutOptions o;
  o.episodes = 2;
  o.max_steps = 16;
  const auto r = mvam::eval::run_rollouts(policy, "bowl_x3", o);
  ASSERT_EQ(r.size(), 2u);
  for (const auto& e : r) {
    EXPECT_NO_THROW(e.validate());
    EXPECT_GT(e.steps, 0);  // the gate does not fire before the first action
    ASSERT_FALSE(e.gate_trace.empty());
    if (!memory)
      for (double q : e.gate_trace) EXPECT_EQ(q, 0.0);  // no gate: q stays 0
  }
}

TEST(ShippedCheckpoints, FullModelLoadsAndActs) { expect_short_episode("full.safetensors", true); }
TEST(ShippedCheckpoints, MemorylessModelLoadsAndActs) { expect_short_episode("none.safetensors", false); }

}  // namespace
