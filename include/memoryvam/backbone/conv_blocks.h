#pragma once
// Convolutional building blocks shared by the image autoencoder and the video UNet (Stable Diffusion layout).
//
// Weights (ResBlock): norm1 [C_in] (GroupNorm γ/β), conv1 [C_out, C_in, 3, 3], emb_proj [C_out, D_emb] (only
// when emb_dim > 0), norm2 [C_out], conv2 [C_out, C_out, 3, 3], skip [C_out, C_in, 1, 1] (only when C_in ≠ C_out).
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

namespace mvam::backbone {

/// Group count for GroupNorm over `channels`: the largest of {max_groups, …, 1} that divides channels.
int64_t group_count(int64_t channels, int64_t max_groups = 32);

struct ResBlockOptions {
  ResBlockOptions(int64_t in_channels, int64_t out_channels) : in_channels_(in_channels), out_channels_(out_channels) {}
  TORCH_ARG(int64_t, in_channels);
  TORCH_ARG(int64_t, out_channels);
  /// Width of the timestep embedding added after conv1; 0 = no embedding input.
  TORCH_ARG(int64_t, emb_dim) = 0;
  TORCH_ARG(int64_t, max_groups) = 32;
};

/// GroupNorm → SiLU → conv3×3 (+ Linear(emb)) → GroupNorm → SiLU → conv3×3, plus a (1×1) skip.
class ResBlockImpl : public torch::nn::Cloneable<ResBlockImpl> {
 public:
  explicit ResBlockImpl(const ResBlockOptions& options);
  void reset() override;
  /// x [N, C_in, h, w], emb [N, D_emb] (undefined when emb_dim = 0) → [N, C_out, h, w].
  at::Tensor forward(const at::Tensor& x, const at::Tensor& emb = {});

  ResBlockOptions options;
  torch::nn::GroupNorm norm1{nullptr}, norm2{nullptr};
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, skip{nullptr};
  torch::nn::Linear emb_proj{nullptr};
};
TORCH_MODULE(ResBlock);

/// Parameters of a ResBlock with these options (for analytic counts of presets too large to build).
int64_t res_block_parameter_count(const ResBlockOptions& options);

}  // namespace mvam::backbone
