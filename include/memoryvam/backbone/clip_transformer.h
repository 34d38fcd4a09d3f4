#pragma once
// The residual transformer both CLIP towers share (OpenAI's clip/model.py `Transformer`): pre-LayerNorm blocks of
// multi-head self-attention and a quick-GELU MLP, with an optional causal mask (the text tower).
//
//   mvam::backbone::ClipTransformer t(mvam::backbone::ClipTransformerOptions(768, 12, 12));
//   at::Tensor y = t(x);   // x [B, L, W] → [B, L, W]
//
// Parameter names per block i: blocks.i.{ln_1, in_proj, out_proj, ln_2, fc1, fc2}.{weight, bias}; in_proj holds
// the query, key and value projections stacked as [3W, W] (OpenAI's in_proj_weight layout), so one GEMM makes
// all three. clip_weights.h maps the published names onto these.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

namespace mvam::backbone {

struct ClipTransformerOptions {
  ClipTransformerOptions(int64_t width, int64_t num_layers, int64_t num_heads)
      : width_(width), num_layers_(num_layers), num_heads_(num_heads) {}
  /// W.
  TORCH_ARG(int64_t, width);
  TORCH_ARG(int64_t, num_layers);
  /// Heads of width W / num_heads each.
  TORCH_ARG(int64_t, num_heads);
  /// Hidden width of the MLP; 0 means 4·W (every published CLIP).
  TORCH_ARG(int64_t, mlp_width) = 0;
  /// Token i attends only to tokens ≤ i (the text tower).
  TORCH_ARG(bool, causal) = false;
 public:
  void validate() const;
};

/// x + Attn(LN₁ x), then + MLP(LN₂ ·) with MLP = fc2(quickgelu(fc1 ·)), quickgelu(u) = u·σ(1.702 u).
class ClipResidualBlockImpl : public torch::nn::Cloneable<ClipResidualBlockImpl> {
 public:
  explicit ClipResidualBlockImpl(const ClipTransformerOptions& options);
  void reset() override;
  /// x [B, L, W]; attn_bias [L, L] added to the attention scores (−∞ above the diagonal when causal) or undefined.
  at::Tensor forward(const at::Tensor& x, const at::Tensor& attn_bias = {});

  ClipTransformerOptions options;
  torch::nn::LayerNorm ln_1{nullptr}, ln_2{nullptr};
  torch::nn::Linear in_proj{nullptr}, out_proj{nullptr}, fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(ClipResidualBlock);

class ClipTransformerImpl : public torch::nn::Cloneable<ClipTransformerImpl> {
 public:
  explicit ClipTransformerImpl(const ClipTransformerOptions& options);
  void reset() override;
  /// x [B, L, W] → [B, L, W].
  at::Tensor forward(const at::Tensor& x);

  ClipTransformerOptions options;
  torch::nn::ModuleList blocks{nullptr};
};
TORCH_MODULE(ClipTransformer);

}  // namespace mvam::backbone
