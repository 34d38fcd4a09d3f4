#include "memoryvam/backbone/conv_blocks.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::backbone {

int64_t group_count(int64_t channels, int64_t max_groups) {
  for (int64_t g = std::min(max_groups, channels); g > 1; --g)
    if (channels % g == 0) return g;
  return 1;
}

ResBlockImpl::ResBlockImpl(const ResBlockOptions& options_) : options(options_) { reset(); }

void ResBlockImpl::reset() {
  const int64_t ci = options.in_channels(), co = options.out_channels();
  if (ci <= 0 || co <= 0) throw Error("ResBlockOptions: channels must be positive");
  norm1 = register_module("norm1", torch::nn::GroupNorm(group_count(ci, options.max_groups()), ci));
  conv1 = register_module("conv1", torch::nn::Conv2d(torch::nn::Conv2dOptions(ci, co, 3).padding(1)));
  if (options.emb_dim() > 0) emb_proj = register_module("emb_proj", torch::nn::Linear(options.emb_dim(), co));
  norm2 = register_module("norm2", torch::nn::GroupNorm(group_count(co, options.max_groups()), co));
  conv2 = register_module("conv2", torch::nn::Conv2d(torch::nn::Conv2dOptions(co, co, 3).padding(1)));
  if (ci != co) skip = register_module("skip", torch::nn::Conv2d(torch::nn::Conv2dOptions(ci, co, 1)));
}

at::Tensor ResBlockImpl::forward(const at::Tensor& x, const at::Tensor& emb) {
  check_shape(x, {-1, options.in_channels(), -1, -1}, "ResBlock input");
  at::Tensor h = conv1(torch::silu(norm1(x)));
  // The noise-level embedding shifts every channel (SD's ResBlock).
  if (options.emb_dim() > 0) {
    check_shape(emb, {x.size(0), options.emb_dim()}, "ResBlock embedding");
    h = h + nn::linear(emb_proj, torch::silu(emb)).unsqueeze(-1).unsqueeze(-1);
  }
  h = conv2(torch::silu(norm2(h)));
  return (skip ? skip(x) : x) + h;
}

int64_t res_block_parameter_count(const ResBlockOptions& o) {
  const int64_t ci = o.in_channels(), co = o.out_channels();
  int64_t n = 2 * ci + (ci * co * 9 + co) + 2 * co + (co * co * 9 + co);
  if (o.emb_dim() > 0) n += o.emb_dim() * co + co;
  if (ci != co) n += ci * co + co;
  return n;
}

}  // namespace mvam::backbone
