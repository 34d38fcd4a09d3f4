#pragma once
// Rectified flow / flow matching (Liu et al. 2022; Lipman et al. 2023), as used by the video DiT and the
// cross-attention action transformer.
//
// Sign convention (Cosmos / SD3 style): t = 0 is data, t = 1 is noise.
//   x_t = (1 − t)·x0 + t·ε,      velocity target v = dx_t/dt = ε − x0.
// Sampling integrates from t = 1 (pure noise) down to t = 0:  x_{t−Δ} = x_t − Δ·v̂(x_t, t).
//
//   at::Tensor t = mvam::diffusion::sample_flow_time(B, opts);
//   at::Tensor xt = mvam::diffusion::flow_interpolate(x0, eps, t);
//   at::Tensor loss = (net(xt, t) - mvam::diffusion::flow_velocity_target(x0, eps)).pow(2).mean();
#include <cstdint>
#include <functional>
#include <string>

#include <ATen/core/Generator.h>
#include <ATen/core/Tensor.h>

namespace mvam::diffusion {

/// x0, eps [B, ...], t [B] in [0, 1] → x_t = (1 − t)·x0 + t·ε, [B, ...].
at::Tensor flow_interpolate(const at::Tensor& x0, const at::Tensor& eps, const at::Tensor& t);
/// v = ε − x0, [B, ...].
at::Tensor flow_velocity_target(const at::Tensor& x0, const at::Tensor& eps);
/// The clean estimate implied by a velocity: x0 = x_t − t·v. x_t, v [B, ...], t [B].
at::Tensor flow_denoised(const at::Tensor& xt, const at::Tensor& v, const at::Tensor& t);

/// [flow]: how training times are drawn and how many Euler steps sampling takes.
struct FlowOptions {
  /// "uniform" (t ~ U(0, 1)) or "logit_normal" (t = sigmoid(N(logit_mean, logit_std²)), SD3).
  std::string time_sampling = "logit_normal";
  double logit_mean = 0.0;
  double logit_std = 1.0;
  int64_t num_steps = 10;
  /// Throws mvam::Error for an unknown time_sampling, logit_std ≤ 0 or num_steps < 1.
  void validate() const;
};

/// Training times t [n] in (0, 1) drawn as FlowOptions says.
at::Tensor sample_flow_time(int64_t n, const FlowOptions& options,
                            c10::optional<at::Generator> generator = c10::nullopt);

/// v̂(x_t, t): x [B, ...], t [B] → velocity [B, ...].
using VelocityField = std::function<at::Tensor(const at::Tensor& x, const at::Tensor& t)>;

/// Euler integration on the uniform grid t_i = 1 − i/n, i = 0..n, from noise [B, ...] to an estimate of x0.
at::Tensor sample_flow_euler(const VelocityField& velocity, const at::Tensor& noise, int64_t num_steps);

}  // namespace mvam::diffusion
