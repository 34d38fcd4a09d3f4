// Noise schedules and EDM samplers against hand-computed values and the closed-form Gaussian ODE solution.
#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/diffusion/sampling.h"
#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace d = mvam::diffusion;

TEST(Sampling, ExponentialSchedule) {
  // exp(linspace(ln 1, ln 0.01, 3)) = 1, 0.1, 0.01; then 0.
  EXPECT_TRUE(mvam::test::all_close(d::exponential_sigmas(3, 0.01, 1.0), torch::tensor({1.0f, 0.1f, 0.01f, 0.0f}), 1e-6));
  EXPECT_EQ(d::exponential_sigmas(10, 0.001, 80).numel(), 11);
}

TEST(Sampling, KarrasSchedule) {
  // ρ = 2, σ ∈ [1, 16]: √σ goes 4 → 2.5 → 1, squared: 16, 6.25, 1; then 0.
  EXPECT_TRUE(mvam::test::all_close(d::karras_sigmas(3, 1.0, 16.0, 2.0), torch::tensor({16.0f, 6.25f, 1.0f, 0.0f}), 1e-5));
}

TEST(Sampling, DdimAndEulerStepsByHand) {
  const auto x = torch::full({2}, 2.0f), den = torch::ones({2});
  // (σ'/σ)·x + (1 − σ'/σ)·D = 0.5·2 + 0.5·1
  EXPECT_TRUE(mvam::test::all_close(d::ddim_step(x, den, 1.0, 0.5), torch::full({2}, 1.5f), 1e-7));
  // x + (σ' − σ)(x − D)/σ = 2 − 0.5·1
  EXPECT_TRUE(mvam::test::all_close(d::euler_step(x, den, 1.0, 0.5), torch::full({2}, 1.5f), 1e-7));
  // Stepping to σ = 0 returns the denoised estimate.
  EXPECT_TRUE(mvam::test::all_close(d::ddim_step(x, den, 3.0, 0.0), den, 1e-7));
  EXPECT_THROW(d::parse_edm_sampler("dpm"), mvam::Error);
}

TEST(Sampling, SamplersSolveTheGaussianProbabilityFlow) {
  // Data N(0, s²): the ideal denoiser is D(x; σ) = x·s²/(s² + σ²) and the ODE maps x(σ_max) to
  // x(0) = x(σ_max) · s / √(s² + σ_max²).
  const double s = 0.5, smax = 20.0;
  d::Denoiser ideal = [&](const at::Tensor& x, const at::Tensor& sigma) {
    return x * (s * s) / (s * s + sigma.view({-1, 1}) * sigma.view({-1, 1}));
  };
  const auto x0 = torch::linspace(-1, 1, 5).view({5, 1}) * smax;
  const auto exact = x0 * (s / std::sqrt(s * s + smax * smax));
  const auto sig = d::karras_sigmas(40, 0.002, smax);
  const auto heun = d::sample_edm(ideal, x0, sig, d::EdmSampler::kHeun);
  const auto euler = d::sample_edm(ideal, x0, sig, d::EdmSampler::kEuler);
  const auto ddim = d::sample_edm(ideal, x0, d::exponential_sigmas(40, 0.002, smax), d::EdmSampler::kDdim);
  const double e_heun = mvam::test::max_abs_diff(heun, exact);
  const double e_euler = mvam::test::max_abs_diff(euler, exact);
  const double e_ddim = mvam::test::max_abs_diff(ddim, exact);
  std::printf("gaussian ODE max error: heun %.2e euler %.2e ddim %.2e\n", e_heun, e_euler, e_ddim);
  // Outputs lie in ±0.5; measured: heun 2.9e-3, euler 2.7e-2, ddim 2.9e-2 (40 steps).
  EXPECT_LT(e_heun, 5e-3);
  EXPECT_LT(e_euler, 5e-2);
  EXPECT_LT(e_ddim, 5e-2);
  EXPECT_LT(e_heun, 0.2 * e_euler);  // second order beats first order
  // First order: four times the steps, about a quarter of the error.
  const auto ddim4 = d::sample_edm(ideal, x0, d::exponential_sigmas(160, 0.002, smax), d::EdmSampler::kDdim);
  const double e_ddim4 = mvam::test::max_abs_diff(ddim4, exact);
  std::printf("ddim 160 steps: %.2e (ratio %.2f)\n", e_ddim4, e_ddim / e_ddim4);
  EXPECT_GT(e_ddim / e_ddim4, 3.0);
}

TEST(Sampling, NetworkEvaluationCounts) {
  int calls = 0;
  d::Denoiser count = [&](const at::Tensor& x, const at::Tensor&) { ++calls; return x * 0; };
  const auto sig = d::karras_sigmas(5, 0.01, 10);
  d::sample_edm(count, torch::ones({1, 2}), sig, d::EdmSampler::kHeun);
  EXPECT_EQ(calls, 9);  // 2n − 1
  calls = 0;
  d::sample_edm(count, torch::ones({1, 2}), sig, d::EdmSampler::kDdim);
  EXPECT_EQ(calls, 5);
}
