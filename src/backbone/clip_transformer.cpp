#include "memoryvam/backbone/clip_transformer.h"

#include <cmath>
#include <limits>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::backbone {

void ClipTransformerOptions::validate() const {
  if (width() <= 0 || num_layers() <= 0 || num_heads() <= 0 || mlp_width() < 0)
    throw Error("ClipTransformerOptions: width, num_layers and num_heads must be positive");
  if (width() % num_heads())
    throw Error("CLIP transformer: width " + std::to_string(width()) + " is not divisible by num_heads " +
                std::to_string(num_heads()) + "; set the encoder's num_heads to a divisor of the width");
}

ClipResidualBlockImpl::ClipResidualBlockImpl(const ClipTransformerOptions& options_) : options(options_) { reset(); }

void ClipResidualBlockImpl::reset() {
  options.validate();
  const int64_t w = options.width(), mlp = options.mlp_width() > 0 ? options.mlp_width() : 4 * w;
  // CLIP's LayerNorms use eps 1e-5 (torch's default), as do Hugging Face's CLIP configs.
  ln_1 = register_module("ln_1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({w}).eps(1e-5)));
  in_proj = register_module("in_proj", torch::nn::Linear(w, 3 * w));
  out_proj = register_module("out_proj", torch::nn::Linear(w, w));
  ln_2 = register_module("ln_2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({w}).eps(1e-5)));
  fc1 = register_module("fc1", torch::nn::Linear(w, mlp));
  fc2 = register_module("fc2", torch::nn::Linear(mlp, w));
}

at::Tensor ClipResidualBlockImpl::forward(const at::Tensor& x, const at::Tensor& attn_bias) {
  const int64_t b = x.size(0), l = x.size(1), w = options.width(), h = options.num_heads(), dh = w / h;
  // One GEMM for q, k, v: [B, L, 3W] → three [B, H, L, dh].
  const at::Tensor qkv = nn::linear(in_proj, ln_1(x)).view({b, l, 3, h, dh}).permute({2, 0, 3, 1, 4});
  at::Tensor scores = torch::matmul(qkv[0], qkv[1].transpose(-2, -1)) * (1.0 / std::sqrt(static_cast<double>(dh)));
  if (attn_bias.defined()) scores = scores + attn_bias;
  const at::Tensor attn = torch::matmul(torch::softmax(scores, -1), qkv[2]);  // [B, H, L, dh]
  at::Tensor y = x + nn::linear(out_proj, attn.transpose(1, 2).reshape({b, l, w}));
  const at::Tensor u = nn::linear(fc1, ln_2(y));
  return y + nn::linear(fc2, u * torch::sigmoid(1.702 * u));
}

ClipTransformerImpl::ClipTransformerImpl(const ClipTransformerOptions& options_) : options(options_) { reset(); }

void ClipTransformerImpl::reset() {
  options.validate();
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.num_layers(); ++i) blocks->push_back(ClipResidualBlock(options));
}

at::Tensor ClipTransformerImpl::forward(const at::Tensor& x) {
  check_shape(x, {-1, -1, options.width()}, "CLIP transformer input");
  at::Tensor bias;
  if (options.causal()) {
    const int64_t l = x.size(1);
    bias = torch::full({l, l}, -std::numeric_limits<float>::infinity(), x.options()).triu(1);
  }
  at::Tensor y = x;
  for (const auto& block : *blocks) y = block->as<ClipResidualBlockImpl>()->forward(y, bias);
  return y;
}

}  // namespace mvam::backbone
