// The varied-speed expert outside collection: the same (seed, speed_min) replays a collected demonstration step for
// step, which is what `memoryvam render --seed S --speed-min V` relies on.
#include "memoryvam/collect/varied_speed_expert.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/collect/demonstrations.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/sim/env.h"
#include "support/error_of.h"
#include "support/temp_dir.h"

namespace mvam::collect {
namespace {

// The actions of one expert episode from `seed`, as the dataset stores them ([T, 7]).
at::Tensor replayed_actions(const std::string& task, uint64_t seed, double speed_min) {
  sim::EnvOptions opts;
  opts.resolution = 32;
  sim::Env env(task, opts);
  auto plain = sim::make_expert(task);
  VariedSpeedExpert expert(*plain, speed_min, seed);
  env.reset(seed);
  std::vector<at::Tensor> actions;
  sim::StepResult r;
  do {
    const sim::Action a = expert.act(env);
    actions.push_back(torch::tensor(std::vector<float>(a.begin(), a.end())));
    r = env.step(a);
  } while (!r.done);
  return torch::stack(actions);
}

TEST(VariedSpeedExpert, ReplaysACollectedDemonstrationFromItsSeed) {
  test::TempDir dir;
  CollectOptions o;
  o.episodes = 2;
  o.resolution = 32;
  o.seed = 5;
  o.speed_min = 0.4;
  collect_demonstrations("bowl_plate", dir.file("d.hdf5"), o);
  const data::DatasetReader reader(dir.file("d.hdf5"));
  ASSERT_EQ(reader.size(), 2);
  for (int64_t i = 0; i < reader.size(); ++i) {
    const data::Episode e = reader.read(i);
    EXPECT_TRUE(torch::equal(replayed_actions("bowl_plate", e.seed, 0.4), e.actions)) << "demo " << i;
    // At full speed the same seed is another episode: the rhythm comes from speed_min, not from the scene.
    EXPECT_FALSE(torch::equal(replayed_actions("bowl_plate", e.seed, 1.0), e.actions)) << "demo " << i;
  }
}

TEST(VariedSpeedExpert, SpeedsOutOfRangeAreRefused) {
  auto plain = sim::make_expert("bowl_plate");
  for (const double speed_min : {0.0, -0.5, 1.5})
    EXPECT_NE(test::error_of([&] { VariedSpeedExpert(*plain, speed_min, 1); })
                  .find("speed_min must be in (0, 1] (1 = full speed)"),
              std::string::npos)
        << speed_min;
}

}  // namespace
}  // namespace mvam::collect
