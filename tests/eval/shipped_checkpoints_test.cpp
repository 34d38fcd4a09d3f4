// The trained checkpoints that `memoryvam demo` evaluates (models/membench/): they load with today's code and drive
// a short episode, so a change of format or architecture cannot silently break them.
#include <algorithm>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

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

// Ended episodes stop costing policy compute (policy::ActionChunker plans for the running ones only): the trained
// policy's episodes end at different steps, by the gate, an overshoot or t_max, and each one's gate trace is the one
// it has when every ended episode is still computed in lockstep (the reference path). Smaller batches round
// differently, and a closed loop can amplify that (docs/policy.md: 1 of 100 episodes ended at another replan), so the
// traces are compared where both episodes ran, to 1e-3: a row given another environment's data differs by far more.
void expect_same_episodes_without_ended_rows(const std::vector<std::string>& overrides) {
  const std::string path = std::string(MVAM_SOURCE_DIR) + "/models/membench/full.safetensors";
  mvam::policy::Policy policy = mvam::policy::Policy::load(path, overrides);
  mvam::eval::RolloutOptions o;
  o.episodes = 6;
  o.videos = 0;
  std::vector<mvam::metrics::EpisodeResult> runs[2];
  for (const bool reference : {false, true}) {
    o.compute_ended = reference;
    runs[reference] = mvam::eval::run_rollouts(policy, "bowl_x3", o);
  }
  const auto& fast = runs[0];
  const auto& ref = runs[1];
  ASSERT_EQ(fast.size(), ref.size());
  int64_t shortest = ref[0].steps, longest = ref[0].steps;
  for (size_t i = 0; i < ref.size(); ++i) {
    SCOPED_TRACE("episode " + std::to_string(i));
    EXPECT_NO_THROW(fast[i].validate());
    // The environment's own word is kept exactly when the environment ended the episode.
    for (const auto* e : {&fast[i], &ref[i]}) {
      const bool by_env = e->end_reason == mvam::metrics::EndReason::kEnvDone ||
                          e->end_reason == mvam::metrics::EndReason::kOvershoot;
      EXPECT_EQ(!e->env_reason.empty(), by_env) << to_string(e->end_reason) << " / '" << e->env_reason << "'";
    }
    const size_t both = std::min(fast[i].gate_trace.size(), ref[i].gate_trace.size());
    EXPECT_GT(both, 0u);
    for (size_t t = 0; t < both; ++t) EXPECT_NEAR(fast[i].gate_trace[t], ref[i].gate_trace[t], 1e-3) << "step " << t;
    shortest = std::min(shortest, ref[i].steps);
    longest = std::max(longest, ref[i].steps);
  }
  // Otherwise no row was ever dropped and the comparison would be vacuous.
  EXPECT_LT(shortest, longest);
}

TEST(ShippedCheckpoints, EpisodesComeOutAsWhenEndedOnesAreStillComputed) { expect_same_episodes_without_ended_rows({}); }
TEST(ShippedCheckpoints, EpisodesComeOutAsWhenEndedOnesAreStillComputedShuffled) {
  expect_same_episodes_without_ended_rows({"recap.shuffle_history=true"});
}
TEST(ShippedCheckpoints, MemorylessModelLoadsAndActs) { expect_short_episode("none.safetensors", false); }

// Shell-game rollouts keep the task's facts at the end of each episode, and they agree with how it ended: a success or
// an overshoot chose the toy's cup, a wrong choice another, a knocked-over cup some cup, anything else none.
TEST(ShippedCheckpoints, ShellGameEpisodesRecordTheirChoice) {
  mvam::policy::Policy policy =
      mvam::policy::Policy::load(std::string(MVAM_SOURCE_DIR) + "/models/membench/none.safetensors");
  mvam::eval::RolloutOptions o;
  o.episodes = 8;
  o.num_envs = 8;
  o.videos = 0;
  std::set<std::string> ends;
  for (const auto& e : mvam::eval::run_rollouts(policy, "shell_game", o)) {
    SCOPED_TRACE("seed " + std::to_string(e.seed) + ", " + e.env_reason);
    ASSERT_EQ(e.task_facts.size(), 5u);
    const int64_t choice = e.task_facts.at("choice"), answer = e.task_facts.at("answer");
    EXPECT_GE(answer, 0);
    EXPECT_LE(answer, 2);
    if (e.success || e.env_reason == "overshoot")
      EXPECT_EQ(choice, answer);
    else if (e.env_reason == "wrong_choice")
      EXPECT_TRUE(choice >= 0 && choice != answer) << choice;
    else if (e.env_reason == "knocked_over")
      EXPECT_GE(choice, 0);
    else
      EXPECT_EQ(choice, -1);
    ends.insert(e.env_reason);
  }
  EXPECT_GE(ends.size(), 2u);  // several kinds of ending, or the checks above were not all exercised
}

}  // namespace
