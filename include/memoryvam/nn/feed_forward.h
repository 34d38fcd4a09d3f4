#pragma once
// Position-wise feed-forward block: [LayerNorm →] Linear(d → m·d) → GELU → Linear(m·d → d).
// Weights: norm (when pre_norm), fc1 [m·d, d], fc2 [d, m·d].
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

namespace mvam::nn {

struct FeedForwardOptions {
  FeedForwardOptions(int64_t dim, int64_t mult) : dim_(dim), mult_(mult) {}
  TORCH_ARG(int64_t, dim);
  TORCH_ARG(int64_t, mult);
  TORCH_ARG(bool, bias) = true;
  /// A LayerNorm before the first Linear (Flamingo's FFN has one).
  TORCH_ARG(bool, pre_norm) = false;
};

class FeedForwardImpl : public torch::nn::Cloneable<FeedForwardImpl> {
 public:
  explicit FeedForwardImpl(const FeedForwardOptions& options);
  void reset() override;
  /// x [..., d] → [..., d]
  at::Tensor forward(const at::Tensor& x);

  FeedForwardOptions options;
  torch::nn::LayerNorm norm{nullptr};
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(FeedForward);

}  // namespace mvam::nn
