// `bench policy`'s census of one call: the stages' work lands in their scopes and scales with the batch.
#include <gtest/gtest.h>

#include "memoryvam/policy/policy_bench.h"
#include "support/fixture.h"

namespace mvam::policy {
namespace {

TEST(PolicyBench, CountsEachStagesWorkInItsScope) {
  for (const std::string backbone : {"unet", "dit"}) {
    SCOPED_TRACE(backbone);
    PolicyBenchOptions o;
    o.warmup = 1;
    o.calls = 2;
    o.episode_steps = 4;
    const PolicyBenchResult one = bench_policy(test::tiny_config(backbone), o);
    o.num_envs = 3;
    const PolicyBenchResult three = bench_policy(test::tiny_config(backbone), o);

    const std::vector<PolicyStageFigures> stages = policy_stage_figures(one);
    std::vector<std::string> names;
    double stage_flops = 0;
    int64_t stage_ops = 0;
    for (const auto& s : stages) {
      names.push_back(s.name);
      stage_flops += s.work.flops;
      stage_ops += s.work.ops;
    }
    EXPECT_EQ(names, (std::vector<std::string>{"preprocess", "frame encoder", "memory", "backbone", "action", "gate",
                                               "postprocess"}));
    // Products and convolutions run only inside the stages (outside them the call draws its noise).
    EXPECT_DOUBLE_EQ(stage_flops, one.call_census.total.flops);
    EXPECT_EQ(one.call_census.scope("").flops, 0.0);
    EXPECT_GT(one.call_census.scope("").ops, 0);
    EXPECT_LT(stage_ops, one.call_census.total.ops);
    for (const auto& s : stages) {
      const bool computes = s.name == "frame encoder" || s.name == "memory" || s.name == "backbone" ||
                            s.name == "action" || s.name == "gate";
      EXPECT_EQ(s.work.flops > 0, computes) << s.name;
      EXPECT_GT(s.work.ops, 0) << s.name;
    }
    // The counts come from the operands' shapes: three environments in one call are three times the backbone's
    // work, in about the same number of operators; the action decoder's denoising steps share their noise
    // conditioning (computed once per call), so its work grows by a little less.
    const core::OpTally b1 = one.call_census.scope(kScopeBackbone), b3 = three.call_census.scope(kScopeBackbone);
    EXPECT_NEAR(b3.flops, 3 * b1.flops, 1e-9 * b3.flops);
    EXPECT_GE(b3.ops, b1.ops);
    EXPECT_LE(b3.ops, b1.ops + b1.ops / 20);
    const core::OpTally a1 = one.call_census.scope(kScopeAction), a3 = three.call_census.scope(kScopeAction);
    EXPECT_GT(a3.flops, 2.5 * a1.flops);
    EXPECT_LT(a3.flops, 3 * a1.flops);
    EXPECT_GT(one.matmul_peak_gflops, 0);
  }
}

}  // namespace
}  // namespace mvam::policy
