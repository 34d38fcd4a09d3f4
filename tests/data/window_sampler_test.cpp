// Window sampler: boundaries, masks and labels on hand-made episodes.
#include <algorithm>
#include <map>

#include "memoryvam/core/error.h"
#include "memoryvam/data/window_sampler.h"
#include "support/fixture.h"

namespace mvam::data {
namespace {

WindowOptions opts() { return WindowOptions().context(3).horizon(2).stride(2).w_eos(3).seed(11); }

TEST(DataWindowSampler, InteriorWindowHasStridedContextAndFuture) {
  // Episode of 10 frames, t = 5: context 1, 3, 5; future 7, 9 (both real); history 0..5; not complete.
  Window w = make_window(/*episode=*/2, /*length=*/10, /*t=*/5, opts());
  EXPECT_EQ(w.episode, 2);
  EXPECT_EQ(w.context, (std::vector<int64_t>{1, 3, 5}));
  EXPECT_EQ(w.future, (std::vector<int64_t>{7, 9}));
  EXPECT_EQ(w.future_valid, (std::vector<bool>{true, true}));
  EXPECT_EQ(w.history_length, 6);
  EXPECT_EQ(w.episode_length, 10);
  EXPECT_FALSE(w.complete);
}

TEST(DataWindowSampler, EpisodeStartAndEndArePadded) {
  // t = 0: the context repeats frame 0, history holds the current frame only.
  Window a = make_window(0, 10, 0, opts());
  EXPECT_EQ(a.context, (std::vector<int64_t>{0, 0, 0}));
  EXPECT_EQ(a.history_length, 1);
  // t = 1: 1-4 and 1-2 clamp to 0.
  EXPECT_EQ(make_window(0, 10, 1, opts()).context, (std::vector<int64_t>{0, 0, 1}));
  // t = 8: future 10 is past the end (T = 10) → repeats frame 9 and is marked invalid; 8 >= 10 - 3 → complete.
  Window b = make_window(0, 10, 8, opts());
  EXPECT_EQ(b.future, (std::vector<int64_t>{9, 9}));
  EXPECT_EQ(b.future_valid, (std::vector<bool>{false, false}));
  EXPECT_TRUE(b.complete);
  // t = 7 is the first complete frame (w_eos = 3: frames 7, 8, 9); its future 9 is real, 11 is not.
  Window c = make_window(0, 10, 7, opts());
  EXPECT_TRUE(c.complete);
  EXPECT_FALSE(make_window(0, 10, 6, opts()).complete);
  EXPECT_EQ(c.future_valid, (std::vector<bool>{true, false}));
  // Out-of-range frames are an error naming the frame.
  EXPECT_THROW(make_window(0, 10, 10, opts()), mvam::Error);
  EXPECT_THROW(make_window(0, 10, -1, opts()), mvam::Error);
}

TEST(DataWindowSampler, CompleteLabelsCountExactlyWEosPerEpisode) {
  WindowSampler s({4, 7, 2}, opts());
  std::vector<int64_t> expected_positive{3, 3, 2};  // an episode shorter than w_eos is complete throughout
  for (int64_t e = 0; e < 3; ++e) {
    auto ws = s.episode_windows(e);
    ASSERT_EQ(static_cast<int64_t>(ws.size()), s.lengths()[static_cast<size_t>(e)]);
    int64_t pos = 0;
    for (const auto& w : ws) pos += w.complete;
    EXPECT_EQ(pos, expected_positive[static_cast<size_t>(e)]) << "episode " << e;
    EXPECT_TRUE(ws.back().complete);
  }
}

TEST(DataWindowSampler, DrawsAreDeterministicPerStepAndCoverFramesUniformly) {
  WindowSampler s({3, 9}, opts());
  EXPECT_EQ(s.num_frames(), 12);
  auto a = s.sample(5, 16), b = s.sample(5, 16), c = s.sample(6, 16);
  ASSERT_EQ(a.size(), 16u);
  bool same = true, differ = false;
  for (size_t i = 0; i < a.size(); ++i) {
    same = same && a[i].episode == b[i].episode && a[i].t == b[i].t;
    differ = differ || a[i].episode != c[i].episode || a[i].t != c[i].t;
  }
  EXPECT_TRUE(same);
  EXPECT_TRUE(differ);
  // Frames are drawn uniformly over all 12, so episode 1 gets 9/12 of the draws (±5 σ over 6000 draws).
  std::map<int64_t, int64_t> per_episode;
  int64_t n = 0;
  for (int64_t step = 0; step < 375; ++step)
    for (const auto& w : s.sample(step, 16)) {
      ++per_episode[w.episode];
      ++n;
      ASSERT_GE(w.t, 0);
      ASSERT_LT(w.t, s.lengths()[static_cast<size_t>(w.episode)]);
    }
  const double share = static_cast<double>(per_episode[1]) / static_cast<double>(n);
  EXPECT_NEAR(share, 0.75, 5 * std::sqrt(0.75 * 0.25 / n));
}

TEST(DataWindowSampler, HistoryStretchIsDrawnOnlyWhenEnabled) {
  WindowSampler plain({30, 40}, opts());
  for (const auto& w : plain.sample(3, 32)) EXPECT_EQ(w.history_stretch, 1.0);
  WindowSampler stretched({30, 40}, WindowOptions(opts()).history_stretch_max(2.0));
  const auto a = stretched.sample(3, 32), b = stretched.sample(3, 32), c = plain.sample(3, 32);
  double lo = 2.0, hi = 1.0;
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].history_stretch, b[i].history_stretch);  // deterministic per step
    EXPECT_EQ(a[i].t, c[i].t);                              // the same frames as without it
    lo = std::min(lo, a[i].history_stretch);
    hi = std::max(hi, a[i].history_stretch);
  }
  EXPECT_GE(lo, 1.0);
  EXPECT_LE(hi, 2.0);
  EXPECT_GT(hi - lo, 0.5);  // spread over the range
  EXPECT_THROW(WindowSampler({3}, WindowOptions().history_stretch_max(0.5)), mvam::Error);
}

TEST(DataWindowSampler, RejectsBadOptionsAndEmptyData) {
  EXPECT_THROW(WindowSampler({}, opts()), mvam::Error);
  EXPECT_THROW(WindowSampler({3, 0}, opts()), mvam::Error);
  EXPECT_THROW(WindowSampler({3}, WindowOptions().stride(0)), mvam::Error);
  EXPECT_THROW(WindowSampler({3}, WindowOptions().w_eos(-1)), mvam::Error);
}

}  // namespace
}  // namespace mvam::data
