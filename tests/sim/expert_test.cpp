// Scripted experts succeed; the full 50-seed rate check is the Slow suite (rates recorded in bench/README.md).
#include <gtest/gtest.h>

#include <cstdio>

#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"

namespace mvam::sim {
namespace {

struct Outcome {
  int successes = 0;
  double tiered = 0;
  int steps = 0;
};

Outcome run_expert(const std::string& task, uint64_t first_seed, int episodes) {
  EnvOptions o;
  o.render_agentview = o.render_eye_in_hand = false;
  Env env(task, o);
  auto expert = make_expert(task);
  Outcome out;
  for (int e = 0; e < episodes; ++e) {
    env.reset(first_seed + e);
    StepResult r;
    do r = env.step(expert->act(env));
    while (!r.done);
    out.successes += r.success;
    out.tiered += double(r.subgoals_done) / r.subgoals_total;
    out.steps += env.t();
    if (!r.success)
      std::printf("[expert] %s seed %llu failed: %s at t=%d, %d/%d subgoals\n", task.c_str(),
                  static_cast<unsigned long long>(first_seed + e), r.end_reason.c_str(), env.t(), r.subgoals_done,
                  r.subgoals_total);
  }
  return out;
}

TEST(SimExpert, EveryTaskSucceedsOnTwoSeeds) {
  for (const auto& spec : task_registry()) {
    const Outcome o = run_expert(spec.name, 1000, 2);
    EXPECT_EQ(o.successes, 2) << spec.name;
    // The expert finishes well inside the horizon.
    EXPECT_LT(o.steps, 2 * spec.max_steps) << spec.name;
  }
}

TEST(SimExpertSlow, EveryTaskAtLeast95PercentOver50Seeds) {
  for (const auto& spec : task_registry()) {
    const Outcome o = run_expert(spec.name, 0, 50);
    std::printf("[expert] %-14s success %2d/50  tiered %.3f  mean steps %.1f / %d\n", spec.name.c_str(), o.successes,
                o.tiered / 50, o.steps / 50.0, spec.max_steps);
    EXPECT_GE(o.successes, 48) << spec.name;
  }
}

}  // namespace
}  // namespace mvam::sim
