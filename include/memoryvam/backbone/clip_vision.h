#pragma once
// CLIP's vision transformer (OpenAI clip/model.py `VisionTransformer`; Hugging Face `CLIPVisionModelWithProjection`):
// a bias-free patch convolution, a class token, learned positions, pre-LayerNorm, the residual transformer, a
// LayerNorm on the class token and a bias-free projection to the joint embedding space.
//
//   mvam::backbone::ClipVision vit(mvam::backbone::ClipVisionOptions::vit_b32());
//   at::Tensor e = vit(pixels);   // pixels [B, 3, 224, 224] (CLIP-normalised) → [B, 512]
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/backbone/clip_transformer.h"

namespace mvam::backbone {

struct ClipVisionOptions {
  /// S: the square input resolution, a multiple of patch_size.
  TORCH_ARG(int64_t, image_size) = 224;
  TORCH_ARG(int64_t, patch_size) = 32;
  /// W.
  TORCH_ARG(int64_t, width) = 768;
  TORCH_ARG(int64_t, num_layers) = 12;
  TORCH_ARG(int64_t, num_heads) = 12;
  /// 0 means 4·W.
  TORCH_ARG(int64_t, mlp_width) = 3072;
  /// D_clip: the projected embedding's width.
  TORCH_ARG(int64_t, embed_dim) = 512;
 public:
  /// ViT-B/32 (the defaults).
  static ClipVisionOptions vit_b32() { return {}; }
  void validate() const;
  /// (S / patch)² + 1 tokens.
  int64_t num_tokens() const;
};

class ClipVisionImpl : public torch::nn::Cloneable<ClipVisionImpl> {
 public:
  explicit ClipVisionImpl(const ClipVisionOptions& options = {});
  void reset() override;
  /// pixels [B, 3, S, S], normalised with CLIP's mean and std (clip_preprocess) → embeddings [B, D_clip].
  at::Tensor forward(const at::Tensor& pixels);

  ClipVisionOptions options;
  at::Tensor patch_embedding;       ///< [W, 3, patch, patch]
  at::Tensor class_embedding;       ///< [W]
  at::Tensor positional_embedding;  ///< [(S / patch)² + 1, W]
  torch::nn::LayerNorm ln_pre{nullptr}, ln_post{nullptr};
  ClipTransformer transformer{nullptr};
  at::Tensor projection;            ///< [D_clip, W] (y = x · projectionᵀ)
};
TORCH_MODULE(ClipVision);

}  // namespace mvam::backbone
