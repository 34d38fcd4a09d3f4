// Demonstration collection at varied speeds (CollectOptions::speed_min): slower stretches, the motion executed as the
// label, the same on every run, still successful demonstrations.
#include "memoryvam/collect/demonstrations.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/data/hdf5_dataset.h"
#include "support/error_of.h"
#include "support/temp_dir.h"

namespace mvam::collect {
namespace {

// The episodes of a collected file.
std::vector<data::Episode> read_all(const std::string& path) {
  const data::DatasetReader reader(path);
  std::vector<data::Episode> out;
  for (int64_t i = 0; i < reader.size(); ++i) out.push_back(reader.read(i));
  return out;
}

// Steps whose recorded action commands motion although the gripper did not move (by less than 0.1 mm): actions
// that were not what the step executed.
int64_t unexecuted_steps(const data::Episode& e) {
  const auto moved = (e.ee_pos.slice(0, 1) - e.ee_pos.slice(0, 0, -1)).abs().amax(1).gt(1e-4);
  const auto commands = e.actions.slice(0, 0, -1).slice(1, 0, 3).abs().amax(1).gt(0.05);
  return commands.logical_and(moved.logical_not()).sum().item<int64_t>();
}

// How often the grip command changes within an episode.
int64_t grip_changes(const data::Episode& e) {
  const auto g = e.actions.select(1, 6);
  return g.slice(0, 1).ne(g.slice(0, 0, -1)).sum().item<int64_t>();
}

// Motion components commanded at full speed (|a| = 1), which the plain expert's clamp gives on long moves.
int64_t full_speed_components(const data::Episode& e) {
  return e.actions.slice(1, 0, 3).abs().ge(1.0f).sum().item<int64_t>();
}

// Collects `task` twice into fresh files, with options a and then b, and reads both back.
std::pair<std::vector<data::Episode>, std::vector<data::Episode>> collect_both(const std::string& task,
                                                                               const CollectOptions& a,
                                                                               const CollectOptions& b) {
  test::TempDir dir;
  collect_demonstrations(task, dir.file("a.hdf5"), a);
  collect_demonstrations(task, dir.file("b.hdf5"), b);
  return {read_all(dir.file("a.hdf5")), read_all(dir.file("b.hdf5"))};
}

CollectOptions small_run(double speed_min) {
  CollectOptions o;
  o.episodes = 3;
  o.resolution = 32;
  o.seed = 11;
  o.speed_min = speed_min;
  return o;
}

TEST(CollectSpeeds, SlowTheMotionAndRecordWhatWasExecuted) {
  const auto [plain, slowed] = collect_both("bowl_x3", small_run(1.0), small_run(0.4));
  ASSERT_EQ(slowed.size(), 3u);
  int64_t plain_len = 0, slow_len = 0;
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_TRUE(slowed[i].success);
    EXPECT_EQ(slowed[i].subgoal_progress[-1].item<int>(), 3);
    plain_len += plain[i].length();
    slow_len += slowed[i].length();
    // Every stretch moves below full speed, and its label is the motion executed (never a step in place).
    EXPECT_GT(full_speed_components(plain[i]), 0) << "demo " << i;
    EXPECT_EQ(full_speed_components(slowed[i]), 0) << "demo " << i;
    EXPECT_LE(unexecuted_steps(slowed[i]), unexecuted_steps(plain[i]) + 1) << "demo " << i;
    EXPECT_EQ(grip_changes(slowed[i]), grip_changes(plain[i])) << "demo " << i;
  }
  // Speeds in [0.4, 1] lengthen bowl_x3's ≈ 82 steps by ≈ 20 on average (measured over 150 demonstrations).
  EXPECT_GT(slow_len, plain_len + 3 * 8);
}

TEST(CollectSpeeds, IsTheSameOnEveryRun) {
  const auto [a, b] = collect_both("bowl_plate", small_run(0.5), small_run(0.5));
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(data::episodes_equal(a[i], b[i])) << "demo " << i;
}

TEST(CollectSpeeds, SpeedsOutOfRangeAreRefused) {
  test::TempDir dir;
  for (const double speed_min : {0.0, 1.5}) {
    EXPECT_NE(test::error_of([&] { collect_demonstrations("bowl_plate", dir.file("x.hdf5"), small_run(speed_min)); })
                  .find("speed_min must be in (0, 1] (1 = full speed)"),
              std::string::npos)
        << speed_min;
  }
  EXPECT_FALSE(std::filesystem::exists(dir.file("x.hdf5")));
}

}  // namespace
}  // namespace mvam::collect
