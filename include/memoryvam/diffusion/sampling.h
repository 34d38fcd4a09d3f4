#pragma once
// Noise schedules and deterministic samplers for EDM-parameterised denoisers D(x; σ) ≈ x0 (x = x0 + σ·ε).
//
//   auto sigmas = mvam::diffusion::exponential_sigmas(10, 0.001, 80.0);   // [11], last entry 0
//   at::Tensor x = torch::randn(shape) * sigmas[0];
//   x = mvam::diffusion::sample_edm(denoiser, x, sigmas, mvam::diffusion::EdmSampler::kDdim);
//
// Every schedule is a 1-D float tensor of n+1 decreasing levels ending with an appended 0 (k-diffusion's
// convention): n network evaluations for Euler/DDIM, 2n−1 for Heun (no correction on the last step to σ = 0).
#include <cstdint>
#include <functional>
#include <string>

#include <ATen/core/Tensor.h>

namespace mvam::diffusion {

/// D(x, sigma): x [B, ...], sigma [B] → denoised estimate [B, ...].
using Denoiser = std::function<at::Tensor(const at::Tensor& x, const at::Tensor& sigma)>;

/// σ_i = exp(linspace(ln σ_max, ln σ_min, n))_i, then 0. Returns [n+1]. (k-diffusion get_sigmas_exponential.)
at::Tensor exponential_sigmas(int64_t n, double sigma_min, double sigma_max);

/// Karras et al. (2022) eq. 5: σ_i = (σ_max^{1/ρ} + i/(n−1)·(σ_min^{1/ρ} − σ_max^{1/ρ}))^ρ, then 0. Returns [n+1].
at::Tensor karras_sigmas(int64_t n, double sigma_min, double sigma_max, double rho = 7.0);

/// Deterministic DDIM update in σ-parameterisation (k-diffusion / MDT sample_ddim, = first-order DPM-Solver):
/// x' = (σ_next/σ)·x + (1 − σ_next/σ)·denoised. σ_next = 0 gives x' = denoised.
at::Tensor ddim_step(const at::Tensor& x, const at::Tensor& denoised, double sigma, double sigma_next);

/// Euler step of the probability-flow ODE dx/dσ = (x − D)/σ: x' = x + (σ_next − σ)·(x − denoised)/σ.
/// (Identical to ddim_step in exact arithmetic; kept separate because Heun builds on it.)
at::Tensor euler_step(const at::Tensor& x, const at::Tensor& denoised, double sigma, double sigma_next);

enum class EdmSampler { kEuler, kHeun, kDdim };
/// "euler" / "heun" / "ddim"; throws mvam::Error naming `what` otherwise.
EdmSampler parse_edm_sampler(const std::string& name, const std::string& what = "edm.sampler");

/// Runs the sampler over `sigmas` [n+1] (last 0) from x_init [B, ...] (already scaled by sigmas[0]).
/// Heun (EDM Algorithm 1, no churn) applies the second-order correction on every step with σ_next > 0.
at::Tensor sample_edm(const Denoiser& denoiser, const at::Tensor& x_init, const at::Tensor& sigmas,
                      EdmSampler sampler);

}  // namespace mvam::diffusion
