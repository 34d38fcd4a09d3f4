#pragma once
// Video Former (VPP): condenses the backbone's per-frame visual features into a short token sequence Z_den
// for the action head.
//
//   mvam::policy::VideoFormer vf(mvam::policy::VideoFormerOptions(/*in_dim=*/320).dim(384).num_latents(14));
//   at::Tensor z = vf(frame_tokens);   // frame_tokens [B, F, N_tok, D_vis] → Z_den [B, F·N_lat, D]
//
// Each layer: per-frame Perceiver cross-attention from the latents onto that frame's feature tokens, temporal
// self-attention across the F frames for each latent, then an FFN; a final LayerNorm. The latents start from
// a learned table [N_lat, D] plus a learned frame embedding [F_max, D]. Paper: 16 frames × 14 latents = 224
// tokens of width 384.
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/core/config.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/feed_forward.h"

namespace mvam::policy {

/// [video_former] section (in_dim is filled from the backbone's feature width).
struct VideoFormerOptions {
  explicit VideoFormerOptions(int64_t in_dim = 0) : in_dim_(in_dim) {}
  /// Width D_vis of the backbone's frame tokens.
  TORCH_ARG(int64_t, in_dim);
  /// Token width D of Z_den.
  TORCH_ARG(int64_t, dim) = 384;
  /// N_lat latents per frame.
  TORCH_ARG(int64_t, num_latents) = 14;
  /// Largest number of frames F (rows of the learned frame embedding).
  TORCH_ARG(int64_t, max_frames) = 16;
  TORCH_ARG(int64_t, num_layers) = 2;
  TORCH_ARG(int64_t, num_heads) = 8;
  TORCH_ARG(int64_t, head_dim) = 48;
  TORCH_ARG(int64_t, ffn_mult) = 4;

 public:
  /// Reads video_former.{dim,num_latents,max_frames,num_layers,num_heads,head_dim,ffn_mult}; in_dim stays 0
  /// until the caller sets it.
  static VideoFormerOptions from(const core::Config& cfg);
  /// Throws mvam::Error unless every size is positive.
  void validate() const;
};

/// One layer: spatial (per-frame) cross-attention, temporal self-attention, FFN; pre-norm residuals.
class VideoFormerLayerImpl : public torch::nn::Cloneable<VideoFormerLayerImpl> {
 public:
  explicit VideoFormerLayerImpl(const VideoFormerOptions& options);
  void reset() override;
  /// latents [B, F, N_lat, D], frame_tokens [B, F, N_tok, D_vis] → [B, F, N_lat, D].
  at::Tensor forward(const at::Tensor& latents, const at::Tensor& frame_tokens);

  VideoFormerOptions options;
  torch::nn::LayerNorm norm_cross{nullptr}, norm_ctx{nullptr}, norm_time{nullptr};
  nn::Attention cross{nullptr}, temporal{nullptr};
  nn::FeedForward ffn{nullptr};
};
TORCH_MODULE(VideoFormerLayer);

class VideoFormerImpl : public torch::nn::Cloneable<VideoFormerImpl> {
 public:
  explicit VideoFormerImpl(const VideoFormerOptions& options);
  void reset() override;
  /// frame_tokens [B, F, N_tok, D_vis] with F ≤ max_frames → Z_den [B, F·N_lat, D] (frame-major order).
  at::Tensor forward(const at::Tensor& frame_tokens);

  VideoFormerOptions options;
  at::Tensor latents;          ///< [N_lat, D]
  at::Tensor frame_embedding;  ///< [F_max, D]
  torch::nn::ModuleList layers{nullptr};
  torch::nn::LayerNorm norm_out{nullptr};
};
TORCH_MODULE(VideoFormer);

}  // namespace mvam::policy
