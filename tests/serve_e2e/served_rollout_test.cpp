// The example robot loop (eval/served_rollout.h): membench episodes driven through the server equal
// eval::run_rollouts on the same policy and seeds, one connection per environment, several at once.
#include <gtest/gtest.h>

#include <thread>

#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/served_rollout.h"
#include "memoryvam/serve/policy_server.h"
#include "memoryvam/sim/task.h"
#include "serve/tiny_policy.h"

using namespace mvam;

namespace {

void expect_served_equal_direct(const std::string& task, size_t num_facts) {
  policy::Policy policy = test::serve_tiny_policy(sim::find_task(task).instruction);
  eval::RolloutOptions direct;
  direct.episodes = 3;
  direct.num_envs = 1;  // B = 1, as each server connection is
  direct.max_steps = 20;
  direct.seed_base = 4242;
  const auto expected = eval::run_rollouts(policy, task, direct);

  serve::PolicyServer server(policy, serve::PolicyServerOptions().port(0).handle_signals(false));
  std::thread thread([&] { server.run(); });
  eval::ServedRolloutOptions o;
  o.client.port = server.port();
  o.episodes = 3;
  o.clients = 2;
  o.max_steps = 20;
  o.seed_base = 4242;
  eval::ServedRolloutResult got;
  std::string error;
  try {
    got = eval::run_served_rollouts(task, o);
  } catch (const std::exception& e) {
    error = e.what();
  }
  server.stop();
  thread.join();
  ASSERT_EQ(error, "");
  ASSERT_EQ(got.episodes.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    const auto &e = expected[i], &g = got.episodes[i];
    EXPECT_EQ(g.seed, e.seed);
    EXPECT_EQ(g.steps, e.steps) << "episode " << i;
    EXPECT_EQ(g.success, e.success) << "episode " << i;
    EXPECT_EQ(g.subgoals_done, e.subgoals_done) << "episode " << i;
    EXPECT_EQ(g.end_reason, e.end_reason) << "episode " << i;
    EXPECT_EQ(g.task_facts.size(), num_facts) << "episode " << i;
    EXPECT_EQ(g.task_facts, e.task_facts) << "episode " << i;
    ASSERT_EQ(g.gate_trace.size(), e.gate_trace.size()) << "episode " << i;
    for (size_t t = 0; t < e.gate_trace.size(); ++t) EXPECT_NEAR(g.gate_trace[t], e.gate_trace[t], 1e-6) << "episode " << i << " step " << t;
  }
  EXPECT_EQ(got.frames, static_cast<int64_t>(got.infer_ms.size() + got.observe_ms.size()));
  EXPECT_GT(got.infer_ms.size(), 0u);
  EXPECT_EQ(server.stats().errors, 0);
}

}  // namespace

TEST(ServeRollout, EpisodesThroughTheServerEqualDirectRollouts) { expect_served_equal_direct("bowl_plate", 0); }

// The shell game's episodes carry their task facts (the toy's slots, the swaps) both ways; 20 steps end during the
// shuffle, so they differ only by seed.
TEST(ServeRollout, ShellGameEpisodesKeepTheirTaskFacts) { expect_served_equal_direct("shell_game", 5); }
