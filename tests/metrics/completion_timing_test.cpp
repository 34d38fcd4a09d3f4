#include "memoryvam/metrics/completion_timing.h"
#include "memoryvam/metrics/episode_result.h"

#include <cmath>

#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace mvam::metrics {
namespace {

TEST(EndReasons, TheEnvironmentsReasonMapsToTheRecordedOne) {
  EXPECT_EQ(env_end_reason("overshoot"), EndReason::kOvershoot);
  EXPECT_EQ(env_end_reason("t_max"), EndReason::kTMax);
  EXPECT_EQ(env_end_reason("object fell"), EndReason::kEnvDone);
  EXPECT_EQ(to_string(env_end_reason("t_max")), "t_max");
}

TEST(CompletionTiming, GateFiringExactlyAtCompletionHasZeroError) {
  const std::vector<double> q{0.0, 0.1, 0.2, 0.95, 0.99};
  const auto e5 = completion_timing(q, 3, 0.5);
  ASSERT_TRUE(e5.abs_error);
  EXPECT_EQ(*e5.fire_step, 3);
  EXPECT_EQ(*e5.abs_error, 0);
  EXPECT_EQ(*completion_timing(q, 3, 0.9).abs_error, 0);
}

TEST(CompletionTiming, EarlyLateAndNever) {
  const std::vector<double> q{0.1, 0.6, 0.7, 0.8, 0.92};
  EXPECT_EQ(*first_crossing(q, 0.5), 1);
  EXPECT_EQ(*first_crossing(q, 0.6), 1);  // ≥ threshold
  EXPECT_EQ(*completion_timing(q, 3, 0.5).abs_error, 2);  // 2 frames early
  EXPECT_EQ(*completion_timing(q, 3, 0.5).signed_error, -2);
  EXPECT_EQ(*completion_timing(q, 2, 0.9).abs_error, 2);  // 2 frames late
  EXPECT_EQ(*completion_timing(q, 2, 0.9).signed_error, 2);
  EXPECT_FALSE(completion_timing(q, 2, 0.95).abs_error);
  EXPECT_THROW(completion_timing(q, -1, 0.5), Error);
}

// q recorded after an episode ended (a lockstep batch steps on) must not move its θ = 0.9 crossing; the record
// refuses such a trace.
TEST(CompletionTiming, SummaryReadsOnlyTheStepsTheEpisodeRan) {
  EpisodeResult e;
  e.task = "bowl_x3";
  e.steps = 4;
  e.completion_step = 3;
  e.end_reason = EndReason::kTMax;
  e.gate_trace = {0.1, 0.2, 0.6, 0.7, 0.8};  // steps 0..4
  auto s = summarize_timing({e}, 0.9);
  EXPECT_EQ(s.episodes, 1);
  EXPECT_EQ(s.fired, 0);
  e.gate_trace.push_back(0.95);  // a sixth value, after the episode ended
  s = summarize_timing({e}, 0.9);
  EXPECT_EQ(s.fired, 0);
  EXPECT_THROW(e.validate(), Error);
  e.steps = 5;  // now the episode ran that step
  EXPECT_NO_THROW(e.validate());
  EXPECT_EQ(summarize_timing({e}, 0.9).fired, 1);
  EXPECT_EQ(summarize_timing({e}, 0.9).mean_abs_error, 2.0);
}

}  // namespace
}  // namespace mvam::metrics
