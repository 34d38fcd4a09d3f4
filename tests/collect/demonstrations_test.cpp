// Demonstration collection: the expert's pauses (CollectOptions::pause_rate) vary the rhythm, hold the gripper still
// under the expert's label, are the same on every run, and still give successful demonstrations.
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

// Steps whose label commands motion although the gripper did not move (by less than 0.1 mm): paused steps, whose
// label is the expert's command for the paused state.
int64_t paused_steps(const data::Episode& e) {
  const auto moved = (e.ee_pos.slice(0, 1) - e.ee_pos.slice(0, 0, -1)).abs().amax(1).gt(1e-4);
  const auto commands = e.actions.slice(0, 0, -1).slice(1, 0, 3).abs().amax(1).gt(0.05);
  return commands.logical_and(moved.logical_not()).sum().item<int64_t>();
}

// How often the grip command changes within an episode.
int64_t grip_changes(const data::Episode& e) {
  const auto g = e.actions.select(1, 6);
  return g.slice(0, 1).ne(g.slice(0, 0, -1)).sum().item<int64_t>();
}

CollectOptions small_run(double pause_rate) {
  CollectOptions o;
  o.episodes = 3;
  o.resolution = 32;
  o.seed = 11;
  o.pause_rate = pause_rate;
  o.pause_max = 12;
  return o;
}

TEST(CollectPauses, HoldTheGripperStillAndKeepTheExpertsLabels) {
  test::TempDir dir;
  collect_demonstrations("bowl_x3", dir.file("plain.hdf5"), small_run(0.0));
  collect_demonstrations("bowl_x3", dir.file("paused.hdf5"), small_run(0.05));
  const auto plain = read_all(dir.file("plain.hdf5"));
  const auto paused = read_all(dir.file("paused.hdf5"));
  ASSERT_EQ(plain.size(), 3u);
  ASSERT_EQ(paused.size(), 3u);
  int64_t plain_len = 0, paused_len = 0, plain_paused = 0, paused_paused = 0;
  for (size_t i = 0; i < 3; ++i) {
    // The same initial states: pauses change the rhythm, not the scene.
    EXPECT_EQ(plain[i].seed, paused[i].seed);
    EXPECT_TRUE(paused[i].success);
    EXPECT_EQ(paused[i].subgoal_progress[-1].item<int>(), 3);
    plain_len += plain[i].length();
    paused_len += paused[i].length();
    plain_paused += paused_steps(plain[i]);
    paused_paused += paused_steps(paused[i]);
    // A pause keeps the grip as it was and its label is the expert's, so the grip opens and closes as often.
    EXPECT_EQ(grip_changes(paused[i]), grip_changes(plain[i])) << "demo " << i;
  }
  // At rate 0.05 and 1..12 steps, bowl_x3's ≈ 82 steps gain ≈ 27 on average. The steps still in place under a
  // moving label account for them (a paused step records the expert's command, never the zero motion it executed).
  EXPECT_GT(paused_len, plain_len + 3 * 10);
  EXPECT_GE(paused_paused - plain_paused, (paused_len - plain_len) * 3 / 4);
}

TEST(CollectPauses, AreTheSameOnEveryRun) {
  test::TempDir dir;
  collect_demonstrations("bowl_plate", dir.file("a.hdf5"), small_run(0.1));
  collect_demonstrations("bowl_plate", dir.file("b.hdf5"), small_run(0.1));
  const auto a = read_all(dir.file("a.hdf5"));
  const auto b = read_all(dir.file("b.hdf5"));
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(data::episodes_equal(a[i], b[i])) << "demo " << i;
}

TEST(CollectPauses, OptionsOutOfRangeAreRefused) {
  test::TempDir dir;
  CollectOptions o = small_run(1.0);
  EXPECT_NE(test::error_of([&] { collect_demonstrations("bowl_plate", dir.file("x.hdf5"), o); })
                .find("pause rate must be in [0, 1)"),
            std::string::npos);
  o = small_run(0.1);
  o.pause_max = 0;
  EXPECT_NE(test::error_of([&] { collect_demonstrations("bowl_plate", dir.file("x.hdf5"), o); })
                .find("pause max must be >= 1"),
            std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(dir.file("x.hdf5")));
}

}  // namespace
}  // namespace mvam::collect
