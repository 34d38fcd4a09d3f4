#include "memoryvam/nn/embedding.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::nn {

at::Tensor sinusoidal_embedding(const at::Tensor& t, int64_t dim, double max_period) {
  check_dim(t, 1, "sinusoidal_embedding input");
  if (dim <= 0 || dim % 2) throw Error("sinusoidal_embedding: dim must be positive and even, got " + std::to_string(dim));
  const int64_t half = dim / 2;
  const at::Tensor freqs =
      torch::exp(-std::log(max_period) * torch::arange(half, t.options().dtype(torch::kFloat)) / half);
  const at::Tensor args = t.to(torch::kFloat).unsqueeze(1) * freqs.unsqueeze(0);  // [B, half]
  return torch::cat({torch::cos(args), torch::sin(args)}, 1);
}

TimestepEmbeddingImpl::TimestepEmbeddingImpl(const TimestepEmbeddingOptions& options_) : options(options_) { reset(); }

void TimestepEmbeddingImpl::reset() {
  fc1 = register_module("fc1", torch::nn::Linear(options.freq_dim(), options.out_dim()));
  fc2 = register_module("fc2", torch::nn::Linear(options.out_dim(), options.out_dim()));
}

at::Tensor TimestepEmbeddingImpl::forward(const at::Tensor& t) {
  return linear(fc2, torch::silu(linear(fc1, sinusoidal_embedding(t, options.freq_dim()))));
}

AdaLNModulationImpl::AdaLNModulationImpl(const AdaLNModulationOptions& options_) : options(options_) { reset(); }

void AdaLNModulationImpl::reset() {
  proj = register_module("proj", torch::nn::Linear(options.cond_dim(), options.dim() * options.num_chunks()));
  torch::NoGradGuard no_grad;
  proj->weight.zero_();
  proj->bias.zero_();
}

std::vector<at::Tensor> AdaLNModulationImpl::forward(const at::Tensor& cond) {
  check_shape(cond, {-1, options.cond_dim()}, "adaLN condition");
  return linear(proj, torch::silu(cond)).chunk(options.num_chunks(), 1);
}

at::Tensor modulate(const at::Tensor& x_normed, const at::Tensor& shift, const at::Tensor& scale) {
  return x_normed * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1);
}

}  // namespace mvam::nn
