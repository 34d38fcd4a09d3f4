#include "memoryvam/nn/feed_forward.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::nn {

FeedForwardImpl::FeedForwardImpl(const FeedForwardOptions& options_) : options(options_) { reset(); }

void FeedForwardImpl::reset() {
  if (options.dim() <= 0 || options.mult() <= 0) throw Error("FeedForwardOptions: dim and mult must be positive");
  const int64_t d = options.dim(), h = options.dim() * options.mult();
  if (options.pre_norm()) norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  fc1 = register_module("fc1", torch::nn::Linear(torch::nn::LinearOptions(d, h).bias(options.bias())));
  fc2 = register_module("fc2", torch::nn::Linear(torch::nn::LinearOptions(h, d).bias(options.bias())));
}

at::Tensor FeedForwardImpl::forward(const at::Tensor& x) {
  at::Tensor h = options.pre_norm() ? norm(x) : x;
  return linear(fc2, torch::gelu(linear(fc1, h)));
}

}  // namespace mvam::nn
