// profile_steps: the forward's time lands in the component scopes that ran (known sleeps inside known scopes), the
// rest is "other", backward and optimizer are timed apart, and the forward FLOPs are the model's. bench_training
// on the tiny preset gives a row per stage, variant and thread count with the components each stage has.
#include <ATen/record_function.h>
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/train/step_profile.h"
#include "memoryvam/train/train_bench.h"
#include "support/temp_dir.h"
#include "train/synthetic_data.h"

namespace mvam::train {
namespace {

// A linear model whose loss sleeps 20 ms in the data scope and 40 ms in the backbone scope.
struct SleepyTask : TrainTask {
  SleepyTask() : layer(torch::nn::Linear(64, 32)) {}
  torch::nn::Module& module() override { return *layer; }
  std::vector<ParamGroup> param_groups() override { return group_parameters(*layer, GroupRules{}); }
  StepOutput compute_loss(int64_t) override {
    at::Tensor x;
    {
      RECORD_USER_SCOPE(kScopeData);
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      x = torch::ones({16, 64});
    }
    StepOutput out;
    {
      RECORD_USER_SCOPE(kScopeBackbone);
      std::this_thread::sleep_for(std::chrono::milliseconds(40));
      out.loss = layer(x).pow(2).mean();
    }
    out.samples = 16;
    return out;
  }
  torch::nn::Linear layer;
};

TEST(StepProfile, ForwardTimeLandsInTheScopesThatRan) {
  SleepyTask task;
  GroupedOptimizer opt(task.param_groups(), OptimizerOptions());
  const StepProfile p = profile_steps(task, opt, /*steps=*/3, /*warmup=*/1);
  EXPECT_EQ(p.steps, 3);
  EXPECT_EQ(p.samples, 16);
  ASSERT_TRUE(p.components.count(kScopeData));
  ASSERT_TRUE(p.components.count(kScopeBackbone));
  EXPECT_FALSE(p.components.count(kScopeMemory));
  EXPECT_GE(p.components.at(kScopeData), 20.0);
  EXPECT_GE(p.components.at(kScopeBackbone), 40.0);
  EXPECT_LT(p.components.at("other"), p.components.at(kScopeData));
  // Each figure is a median over the steps, and a sum of medians may exceed the median of the sums by the steps'
  // jitter (seen once: 60.74 against 60.69 ms), hence the millisecond of slack; the sleeps are 60 ms together.
  EXPECT_GE(p.forward_ms + 1.0, p.components.at(kScopeData) + p.components.at(kScopeBackbone));
  EXPECT_GE(p.step_ms, p.forward_ms);
  EXPECT_GT(p.backward_ms, 0.0);
  EXPECT_GT(p.optimizer_ms, 0.0);
  // The linear layer's forward: 2 · 16 · 64 · 32 multiply-adds (the square and mean are not matmuls).
  EXPECT_NEAR(p.forward_gflop * 1e9, 2.0 * 16 * 64 * 32, 0.05 * 2.0 * 16 * 64 * 32);
  EXPECT_THROW(profile_steps(task, opt, 0), Error);
}

TEST(TrainBench, TinyPresetRowsHaveEachStagesComponents) {
  test::TempDir dir;
  const std::string file = dir.file("demos.hdf5");
  test::write_synthetic_dataset(file, 0, 2, 40);
  TrainBenchOptions o;
  o.threads = {1};
  o.steps = 1;
  o.warmup = 0;
  const auto rows = bench_training(core::Config::load_preset("tiny"), {file}, o);
  ASSERT_EQ(rows.size(), 4u);  // (none, full) × (stage1, stage2)
  for (const auto& r : rows) {
    SCOPED_TRACE(r.stage + " " + r.variant);
    const auto& c = r.profile.components;
    EXPECT_GT(r.profile.step_ms, 0.0);
    EXPECT_TRUE(c.count(kScopeData));
    EXPECT_TRUE(c.count(kScopeBackbone));
    EXPECT_EQ(c.count(kScopeMemory) > 0, r.variant == "full");
    EXPECT_EQ(c.count(kScopeDecoder) > 0, r.stage == "stage2");
    EXPECT_GT(r.profile.forward_gflop, 0.0);
  }
  o.variants = {"most"};
  EXPECT_THROW(bench_training(core::Config::load_preset("tiny"), {file}, o), Error);
}

}  // namespace
}  // namespace mvam::train
