#include "memoryvam/eval/eval_config.h"

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace mvam::eval {
namespace {

TEST(EvalConfig, DefaultsAndOverrides) {
  const auto d = EvalOptions::from(core::Config::from_string("", "empty"));
  EXPECT_EQ(d.episodes, 20);
  EXPECT_EQ(d.episode_seed(3), 1000003);
  EXPECT_EQ(d.stop_ratio.w_pre(), 48);
  EXPECT_DOUBLE_EQ(d.stop_ratio.control_hz(), 20.0);
  const auto o = EvalOptions::from(core::Config::from_string(
      "[sim]\ncontrol_hz = 10.0\n[eval]\nepisodes = 5\ncontrol_hz = 20.0\ntiming_thresholds = [0.5]\n", "t"));
  EXPECT_EQ(o.episodes, 5);
  EXPECT_DOUBLE_EQ(o.stop_ratio.control_hz(), 10.0);  // the simulator's rate wins
  EXPECT_EQ(stop_windows(o.stop_ratio).pre, 24);
  EXPECT_EQ(o.timing_thresholds.size(), 1u);
  EXPECT_THROW(EvalOptions::from(core::Config::from_string("[eval]\nepisodes = 0\n", "t")), Error);
  EXPECT_THROW(EvalOptions::from(core::Config::from_string("[eval]\ntiming_thresholds = [1.5]\n", "t")), Error);
}

TEST(EvalConfig, PresetsParse) {
  for (const char* preset : {"tiny", "small", "paper"}) {
    const auto o = EvalOptions::from(core::Config::load_preset(preset));
    EXPECT_GE(o.episodes, 1) << preset;
  }
}

}  // namespace
}  // namespace mvam::eval
