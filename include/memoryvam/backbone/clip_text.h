#pragma once
// CLIP's text transformer (OpenAI clip/model.py `encode_text`; Hugging Face `CLIPTextModelWithProjection`): token
// and learned position embeddings, the residual transformer with a causal mask, a final LayerNorm, and the
// end-of-text token's feature through the bias-free text projection.
//
//   mvam::backbone::ClipText text(options);
//   auto out = text(ids);   // ids [B, L] int64 (clip_tokenizer.h) → tokens [B, L, W], pooled [B, D]
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/backbone/clip_transformer.h"

namespace mvam::backbone {

struct ClipTextOptions {
  TORCH_ARG(int64_t, vocab_size) = 49408;
  /// L_max: learned positions (77 in every published CLIP).
  TORCH_ARG(int64_t, context_length) = 77;
  /// W (512 for ViT-B/32's text tower).
  TORCH_ARG(int64_t, width) = 512;
  TORCH_ARG(int64_t, num_layers) = 12;
  TORCH_ARG(int64_t, num_heads) = 8;
  /// 0 means 4·W.
  TORCH_ARG(int64_t, mlp_width) = 2048;
  /// Width of the pooled, projected vector.
  TORCH_ARG(int64_t, embed_dim) = 512;
 public:
  void validate() const;
};

struct ClipTextOutput {
  at::Tensor tokens;  ///< [B, L, W] after the final LayerNorm (every position; the caller masks past end-of-text)
  at::Tensor pooled;  ///< [B, D]: tokens at the end-of-text position · projectionᵀ
};

class ClipTextImpl : public torch::nn::Cloneable<ClipTextImpl> {
 public:
  explicit ClipTextImpl(const ClipTextOptions& options = {});
  void reset() override;
  /// ids [B, L] int64 with L ≤ context_length. The end-of-text token is the largest id of a row (CLIP's
  /// vocabulary puts it last), as in OpenAI's encode_text; padding may be 0 (OpenAI) or end-of-text (Hugging Face).
  ClipTextOutput forward(const at::Tensor& ids);

  ClipTextOptions options;
  at::Tensor token_embedding;       ///< [V, W]
  at::Tensor positional_embedding;  ///< [L_max, W]
  ClipTransformer transformer{nullptr};
  torch::nn::LayerNorm ln_final{nullptr};
  at::Tensor projection;            ///< [D, W]
};
TORCH_MODULE(ClipText);

}  // namespace mvam::backbone
