// Rectified-flow interpolation, velocity target and Euler sampling against hand-computed values.
#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/diffusion/rectified_flow.h"
#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace d = mvam::diffusion;

TEST(RectifiedFlow, InterpolationAndTargetByHand) {
  const auto x0 = torch::ones({2, 3}), eps = torch::full({2, 3}, 3.0f);
  const auto t = torch::tensor({0.25f, 1.0f});
  const auto xt = d::flow_interpolate(x0, eps, t);
  // (1 − .25)·1 + .25·3 = 1.5; t = 1 gives the noise.
  EXPECT_TRUE(mvam::test::all_close(xt[0], torch::full({3}, 1.5f), 1e-7));
  EXPECT_TRUE(mvam::test::all_close(xt[1], torch::full({3}, 3.0f), 1e-7));
  // v = ε − x0 = 2, and x0 = x_t − t·v recovers the data.
  const auto v = d::flow_velocity_target(x0, eps);
  EXPECT_TRUE(mvam::test::all_close(v, torch::full({2, 3}, 2.0f), 1e-7));
  EXPECT_TRUE(mvam::test::all_close(d::flow_denoised(xt, v, t), x0, 1e-6));
}

TEST(RectifiedFlow, EulerWithTheTrueStraightVelocityIsExact) {
  const auto x0 = torch::tensor({{0.3f, -2.0f}}), eps = torch::tensor({{1.0f, 0.5f}});
  d::VelocityField v = [&](const at::Tensor&, const at::Tensor&) { return eps - x0; };
  EXPECT_TRUE(mvam::test::all_close(d::sample_flow_euler(v, eps, 7), x0, 1e-6));
}

TEST(RectifiedFlow, EulerSolvesTheGaussianFlow) {
  // Data N(0, s²): std(t) = √((1−t)²s² + t²); the flow is x_t = x_1·std(t), v(x, t) = x·std'(t)/std(t).
  const double s = 0.3;
  d::VelocityField v = [&](const at::Tensor& x, const at::Tensor& t) {
    const auto tt = t.view({-1, 1});
    const auto var = (1 - tt).pow(2) * s * s + tt.pow(2);
    return x * (-(1 - tt) * s * s + tt) / var;
  };
  const auto noise = torch::linspace(-2, 2, 5).view({5, 1});
  const auto out = d::sample_flow_euler(v, noise, 400);
  EXPECT_TRUE(mvam::test::all_close(out, noise * s, 5e-3));
}

TEST(RectifiedFlow, TimeSampling) {
  d::FlowOptions o;
  auto gen = at::detail::createCPUGenerator(5);
  const auto t = d::sample_flow_time(50000, o, gen);
  EXPECT_GT(t.min().item<double>(), 0.0);
  EXPECT_LT(t.max().item<double>(), 1.0);
  EXPECT_NEAR(torch::logit(t).mean().item<double>(), 0.0, 0.02);
  EXPECT_NEAR(torch::logit(t).std().item<double>(), 1.0, 0.02);
  o.time_sampling = "uniform";
  EXPECT_NEAR(d::sample_flow_time(50000, o, gen).mean().item<double>(), 0.5, 0.01);
  o.time_sampling = "beta";
  EXPECT_THROW(o.validate(), mvam::Error);
}
