#pragma once
// Noise schedules and updates for action chunks: EDM (Karras et al. 2022) preconditioning, the truncated
// log-logistic training density, the exponential σ schedule and the deterministic DDIM-style update used by
// VPP's GCDenoiser/MDT action heads, plus the rectified-flow interpolation used by the flow action transformer.
//
//   auto s = mvam::policy::exponential_sigmas(10, 1e-3, 80.0);     // [11]: 10 σ's, then 0
//   for (int i = 0; i + 1 < s.size(0); ++i) x = ddim_step(x, denoised(x, s[i]), s[i], s[i + 1]);
//
// These live in policy because the diffusion area's samplers target video latents; the formulas are the
// standard k-diffusion ones (sample_ddim in MDT / VPP) and are checked against hand-computed values.
#include <ATen/core/Tensor.h>
#include <ATen/core/Generator.h>

namespace mvam::policy {

/// The four EDM preconditioning coefficients for one σ tensor (any shape, same shape out).
///   c_skip = σd² / (σ² + σd²),  c_out = σ·σd / √(σ² + σd²),  c_in = 1 / √(σ² + σd²),  c_noise = ln(σ) / 4.
struct EdmCoefficients {
  at::Tensor c_skip, c_out, c_in, c_noise;
};
EdmCoefficients edm_coefficients(const at::Tensor& sigma, double sigma_data);

/// σ drawn from a log-logistic distribution with location ln(loc) and scale `scale`, truncated to
/// [sigma_min, sigma_max] by inverse-CDF sampling: σ = exp(logit(u)·scale + ln loc), u uniform on
/// [cdf(sigma_min), cdf(sigma_max)]. Returns [n] float. VPP uses loc = σ_data = 0.5, scale = 0.5.
at::Tensor sample_log_logistic(int64_t n, double loc, double scale, double sigma_min, double sigma_max,
                               c10::optional<at::Generator> generator = c10::nullopt);

/// Exponential (log-linear) schedule: num_steps values from sigma_max down to sigma_min, evenly spaced in ln σ,
/// followed by a final 0. Returns [num_steps + 1] float.
at::Tensor exponential_sigmas(int64_t num_steps, double sigma_min, double sigma_max);

/// Deterministic DDIM-style update from σ to σ_next given the denoised estimate D(x; σ):
///   x_next = (σ_next / σ)·x + (1 − σ_next / σ)·D   (k-diffusion's sample_ddim: t = −ln σ,
///   x ← (σ(t_next)/σ(t))·x − expm1(−h)·D). With σ_next = 0 it returns D.
at::Tensor ddim_step(const at::Tensor& x, const at::Tensor& denoised, double sigma, double sigma_next);

/// Rectified flow: x_t = (1 − t)·a + t·ε with t [B] in [0, 1] broadcast over a [B, ...]; velocity target ε − a.
at::Tensor flow_interpolate(const at::Tensor& actions, const at::Tensor& noise, const at::Tensor& t);

/// Euler step of the flow ODE from t to t_next (t decreasing towards 0 = data): x + (t_next − t)·v.
at::Tensor flow_euler_step(const at::Tensor& x, const at::Tensor& velocity, double t, double t_next);

}  // namespace mvam::policy
