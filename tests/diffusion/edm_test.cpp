// EDM preconditioning, loss weight and noise-level sampling against hand-computed values.
#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/diffusion/edm.h"
#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace d = mvam::diffusion;

TEST(Edm, CoefficientsMatchHandComputedValues) {
  d::EdmPreconditioning pre(0.5);
  const auto c = pre.coefficients(torch::tensor({1.0f, 2.0f}));
  // σ = 1: c_skip = .25/1.25, c_out = .5/√1.25, c_in = 1/√1.25, c_noise = 0.
  // σ = 2: c_skip = .25/4.25, c_out = 1/√4.25, c_in = 1/√4.25, c_noise = ln 2 / 4.
  EXPECT_TRUE(mvam::test::all_close(c.skip, torch::tensor({0.2f, 0.0588235294f}), 1e-6));
  EXPECT_TRUE(mvam::test::all_close(c.out, torch::tensor({0.4472135955f, 0.4850712501f}), 1e-6));
  EXPECT_TRUE(mvam::test::all_close(c.in, torch::tensor({0.8944271910f, 0.4850712501f}), 1e-6));
  EXPECT_TRUE(mvam::test::all_close(c.noise, torch::tensor({0.0f, 0.1732867951f}), 1e-6));
  // λ(σ) = (σ² + σ_d²)/(σ σ_d)²: 1.25/0.25 = 5 and 4.25/1 = 4.25.
  EXPECT_TRUE(mvam::test::all_close(pre.loss_weight(torch::tensor({1.0f, 2.0f})), torch::tensor({5.0f, 4.25f}), 1e-5));
}

TEST(Edm, CombineIsSkipPlusOut) {
  d::EdmPreconditioning pre(1.0);
  // σ = 1, σ_d = 1: c_skip = 0.5, c_out = 1/√2. x = 2, F = 1 → 1 + 0.70710678.
  const auto x = torch::full({1, 2, 3}, 2.0f);
  const auto f = torch::ones({1, 2, 3});
  EXPECT_TRUE(mvam::test::all_close(pre.combine(x, f, torch::ones({1})), torch::full({1, 2, 3}, 1.70710678f), 1e-6));
  EXPECT_THROW(d::EdmPreconditioning(0.0), mvam::Error);
}

TEST(Edm, PreconditionedTargetHasUnitVarianceAtEveryLevel) {
  // The point of c_in / c_out: for data of std σ_d, the input c_in·x and the effective target
  // (x0 − c_skip·x)/c_out both have unit variance.
  d::EdmPreconditioning pre(0.5);
  torch::manual_seed(0);
  for (float s : {0.05f, 0.5f, 5.0f}) {
    const auto x0 = torch::randn({200000}) * 0.5;
    const auto x = x0 + s * torch::randn({200000});
    const auto c = pre.coefficients(torch::tensor({s}));
    EXPECT_NEAR((x * c.in).std().item<double>(), 1.0, 0.01) << "sigma " << s;
    EXPECT_NEAR(((x0 - c.skip * x) / c.out).std().item<double>(), 1.0, 0.01) << "sigma " << s;
  }
}

TEST(Edm, LogNormalSigmaHasTheRequestedLogMoments) {
  auto gen = at::detail::createCPUGenerator(7);
  const auto s = d::sample_log_normal_sigma(100000, -1.2, 1.2, gen);
  EXPECT_NEAR(s.log().mean().item<double>(), -1.2, 0.02);
  EXPECT_NEAR(s.log().std().item<double>(), 1.2, 0.02);
}

TEST(Edm, LogLogisticSigmaIsTruncatedAndCentred) {
  auto gen = at::detail::createCPUGenerator(3);
  // Wide bounds: the median of a logistic in ln σ is exp(loc).
  const auto wide = d::sample_log_logistic_sigma(100000, std::log(0.5), 0.5, 1e-4, 1e4, gen);
  EXPECT_NEAR(wide.median().item<double>(), 0.5, 0.01);
  // Narrow bounds: every draw lies inside.
  const auto narrow = d::sample_log_logistic_sigma(10000, std::log(0.5), 0.5, 0.1, 2.0, gen);
  EXPECT_GE(narrow.min().item<double>(), 0.1 - 1e-6);
  EXPECT_LE(narrow.max().item<double>(), 2.0 + 1e-6);
  EXPECT_LT(narrow.min().item<double>(), 0.12);  // the truncation is actually reached
  // Same seed, same draws.
  auto g1 = at::detail::createCPUGenerator(11), g2 = at::detail::createCPUGenerator(11);
  EXPECT_TRUE(torch::equal(d::sample_log_logistic_sigma(8, 0.0, 0.5, 0.01, 10, g1),
                           d::sample_log_logistic_sigma(8, 0.0, 0.5, 0.01, 10, g2)));
}
