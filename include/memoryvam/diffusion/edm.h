#pragma once
// EDM (Karras et al. 2022, "Elucidating the Design Space of Diffusion-Based Generative Models"):
// preconditioning, loss weighting and training noise levels. Used by the video UNet (σ_data from [edm]) and the
// diffusion action head (σ_data = 0.5).
//
//   mvam::diffusion::EdmPreconditioning pre(/*sigma_data=*/0.5);
//   auto c = pre.coefficients(sigma);                       // sigma [B]
//   at::Tensor denoised = c.skip * x + c.out * net(c.in * x, c.noise);   // broadcast over trailing dims
//   at::Tensor loss = (pre.loss_weight(sigma) * (denoised - x0)²).mean();
//
// Denoiser convention: D(x; σ) estimates the clean sample x0 from x = x0 + σ·ε.
#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>
#include <ATen/core/Generator.h>

namespace mvam::diffusion {

/// The four preconditioning coefficients for a batch of noise levels, each [B] (c_noise too).
struct EdmCoefficients {
  at::Tensor skip;   ///< c_skip(σ) = σ_d² / (σ² + σ_d²)
  at::Tensor out;    ///< c_out(σ)  = σ·σ_d / √(σ² + σ_d²)
  at::Tensor in;     ///< c_in(σ)   = 1 / √(σ² + σ_d²)
  at::Tensor noise;  ///< c_noise(σ) = ¼·ln σ
};

/// EDM's network preconditioning for data of standard deviation σ_data.
struct EdmPreconditioning {
  explicit EdmPreconditioning(double sigma_data = 0.5);
  double sigma_data;

  /// sigma [B] (positive) → the coefficients, each [B].
  EdmCoefficients coefficients(const at::Tensor& sigma) const;
  /// λ(σ) = (σ² + σ_d²) / (σ·σ_d)², [B] → [B]; makes the effective network target unit-variance.
  at::Tensor loss_weight(const at::Tensor& sigma) const;
  /// D = c_skip·x + c_out·F with F the raw network output; x, F [B, ...], sigma [B].
  at::Tensor combine(const at::Tensor& x, const at::Tensor& network_out, const at::Tensor& sigma) const;
};

/// Reshapes a per-sample [B] tensor to [B, 1, ..., 1] so it broadcasts against `like` [B, ...].
at::Tensor expand_like(const at::Tensor& per_sample, const at::Tensor& like);

/// Training noise levels ln σ ~ N(p_mean, p_std²) (EDM's log-normal). Returns [n].
at::Tensor sample_log_normal_sigma(int64_t n, double p_mean, double p_std,
                                   c10::optional<at::Generator> generator = c10::nullopt);

/// Truncated log-logistic noise levels (k-diffusion's rand_log_logistic, used by VPP/MDT action heads):
/// ln σ is logistic with location `loc` (VPP: ln σ_data) and scale `scale` (VPP: 0.5), drawn by inverting the
/// CDF on [F(ln σ_min), F(ln σ_max)] so every draw lies in [σ_min, σ_max]. Returns [n].
at::Tensor sample_log_logistic_sigma(int64_t n, double loc, double scale, double sigma_min, double sigma_max,
                                     c10::optional<at::Generator> generator = c10::nullopt);

/// The hyper-parameters of an EDM video or action model ([edm] section).
struct EdmOptions {
  double sigma_data = 0.5;
  /// Training σ: log-normal(p_mean, p_std).
  double p_mean = -1.2;
  double p_std = 1.2;
  /// Sampling range and Karras ρ.
  double sigma_min = 0.002;
  double sigma_max = 80.0;
  double rho = 7.0;
  /// Default sampler steps and kind ("heun", "euler", "ddim").
  int64_t num_steps = 10;
  std::string sampler = "heun";
  /// Throws mvam::Error unless σ_data, p_std > 0, 0 < σ_min < σ_max, rho > 0, num_steps ≥ 1, sampler known.
  void validate() const;
};

}  // namespace mvam::diffusion
