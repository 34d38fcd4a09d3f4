#include "memoryvam/diffusion/rectified_flow.h"

#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/diffusion/edm.h"

namespace mvam::diffusion {

at::Tensor flow_interpolate(const at::Tensor& x0, const at::Tensor& eps, const at::Tensor& t) {
  if (x0.sizes() != eps.sizes()) throw Error("flow_interpolate: x0 " + shape_string(x0.sizes()) + " and noise " + shape_string(eps.sizes()) + " differ");
  const at::Tensor tt = expand_like(t, x0);
  return (1 - tt) * x0 + tt * eps;
}

at::Tensor flow_velocity_target(const at::Tensor& x0, const at::Tensor& eps) { return eps - x0; }

at::Tensor flow_denoised(const at::Tensor& xt, const at::Tensor& v, const at::Tensor& t) {
  return xt - expand_like(t, xt) * v;
}

void FlowOptions::validate() const {
  if (time_sampling != "uniform" && time_sampling != "logit_normal")
    throw Error("flow.time_sampling must be \"uniform\" or \"logit_normal\", got \"" + time_sampling + "\"");
  if (!(logit_std > 0)) throw Error("flow.logit_std must be positive");
  if (num_steps < 1) throw Error("flow.num_steps must be at least 1");
}

at::Tensor sample_flow_time(int64_t n, const FlowOptions& options, c10::optional<at::Generator> generator) {
  if (options.time_sampling == "uniform") return core::shard_rand({n}, generator, torch::kFloat);
  return torch::sigmoid(core::shard_randn({n}, generator, torch::kFloat) * options.logit_std + options.logit_mean);
}

at::Tensor sample_flow_euler(const VelocityField& velocity, const at::Tensor& noise, int64_t num_steps) {
  if (num_steps < 1) throw Error("sample_flow_euler: num_steps must be at least 1");
  at::Tensor x = noise;
  const int64_t b = noise.size(0);
  for (int64_t i = 0; i < num_steps; ++i) {
    const double t = 1.0 - static_cast<double>(i) / num_steps;
    const double dt = 1.0 / num_steps;
    x = x - dt * velocity(x, torch::full({b}, t, noise.options()));
  }
  return x;
}

}  // namespace mvam::diffusion
