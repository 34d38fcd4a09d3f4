#pragma once
// The published CLIP towers behind the FrameEncoder / TextEncoder interfaces ([frame_encoder] / [text_encoder]
// kind = "clip"). Every size comes from the weight file (clip_weights.h); docs/backbone.md says how to get it.
//
//   auto enc = mvam::backbone::make_frame_encoder(cfg);   // kind = "clip", weights = "ViT-B-32.safetensors"
//   at::Tensor x = enc->encode(frames);                   // uint8 [B, H, W, 3] → [B, 512]
#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "memoryvam/backbone/clip_text.h"
#include "memoryvam/backbone/clip_tokenizer.h"
#include "memoryvam/backbone/clip_vision.h"
#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/backbone/text_encoder.h"

namespace mvam::core {
class Config;
}

namespace mvam::backbone {

/// What stops the config's CLIP encoders from loading, one line per problem (unset or missing weight, vocab or
/// merges files), without reading the weights; empty when no encoder is kind "clip" or all files exist.
/// `memoryvam info` and `memoryvam doctor` print these.
std::vector<std::string> clip_setting_problems(const core::Config& cfg);

/// CLIP's image preprocessing (clip.load's transform; Hugging Face's CLIPImageProcessor): the shortest side resized
/// to `size` with bicubic interpolation (antialiased, PIL's kernel; width then height, each pass rounded to
/// 8-bit levels as PIL does for 8-bit images), the centre size × size crop, /255, then per-channel (x − mean) / std with mean (0.48145466,
/// 0.4578275, 0.40821073) and std (0.26862954, 0.26130258, 0.27577711). Accepts what FrameEncoder::encode does:
/// uint8 [B, H, W, 3] or [B, 3, H, W], or float [B, 3, H, W] in [−1, 1]. Returns float [B, 3, size, size].
at::Tensor clip_preprocess(const at::Tensor& frames, int64_t size);

struct ClipFrameEncoderOptions {
  /// A CLIP safetensors file in Hugging Face or OpenAI names (the text tower may be absent).
  std::string weights;
  /// Attention heads; 0 = width / 64 (every published CLIP).
  int64_t num_heads = 0;
  /// L2-normalise the embedding (CLIP's similarity space). Off by default: the paper's memory reads the projected
  /// image embedding (encode_image's output, norm ≈ 10 for ViT-B/32), and its Recap Compressor starts with a
  /// learned projection and LayerNorm, so the scale is learned either way.
  bool normalize = false;
};

/// [frame_encoder] kind = "clip": the vision tower's projected class-token embedding, D_clip = the file's
/// projection width (512 for ViT-B/32).
class ClipFrameEncoder : public FrameEncoder {
 public:
  explicit ClipFrameEncoder(const ClipFrameEncoderOptions& options);
  at::Tensor encode(const at::Tensor& frames) const override;
  void to(const c10::Device& device) override { model_->to(device); }
  c10::Device device() const override { return model_->projection.device(); }
  int64_t dim() const override { return model_->options.embed_dim(); }
  /// "clip:<file name>:<fingerprint of the weights>:<sizes>" — embedding caches from other weights are refused.
  std::string name() const override { return name_; }
  const ClipVisionOptions& vision_options() const { return model_->options; }

 private:
  ClipFrameEncoderOptions options_;
  ClipVision model_{nullptr};
  std::string name_;
};

struct ClipTextEncoderOptions {
  /// A CLIP safetensors file in Hugging Face or OpenAI names (the vision tower may be absent).
  std::string weights;
  /// Hugging Face's vocab.json; empty for OpenAI's merges-only file.
  std::string vocab;
  /// Hugging Face's merges.txt or OpenAI's bpe_simple_vocab_16e6.txt.gz.
  std::string merges;
  int64_t num_heads = 0;
};

/// [text_encoder] kind = "clip": tokens = the final-LayerNorm sequence [B, 77, W] (masked after end-of-text, as the
/// backbones' cross-attention reads it), pooled = the end-of-text feature through the text projection [B, D].
class ClipTextEncoder : public TextEncoder {
 public:
  explicit ClipTextEncoder(const ClipTextEncoderOptions& options);
  TextEncoding encode(const std::vector<std::string>& texts) const override;
  int64_t token_dim() const override { return model_->options.width(); }
  int64_t pooled_dim() const override { return model_->options.embed_dim(); }
  int64_t max_length() const override { return model_->options.context_length(); }
  std::string name() const override { return name_; }
  const ClipTokenizer& tokenizer() const { return tokenizer_; }

 private:
  ClipTextEncoderOptions options_;
  ClipText model_{nullptr};
  ClipTokenizer tokenizer_;
  std::string name_;
};

}  // namespace mvam::backbone
