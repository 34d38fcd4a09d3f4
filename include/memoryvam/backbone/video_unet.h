#pragma once
// The video UNet (VPP / Stable Video Diffusion family) in latent space, trained with EDM preconditioning, with
// Pathway 1 memory injection by decoupled cross-attention in every transformer block.
//
// Input per frame: [c_in·x_noisy (C) ; clean context latent (C) ; context flag (1)] for the F = r + H_v frames
// (context frames: zeros, their latent, 1; future frames: the noisy latent, zeros, 0). The UNet is a stack of
// levels (ResBlocks + SpatioTemporalBlock where attention is enabled, stride-2 downsampling), a middle (ResBlock,
// SpatioTemporalBlock, ResBlock) and a mirrored decoder with skip connections; the output F(·) of the future
// frames is combined as D = c_skip·x + c_out·F (EDM). Noise conditioning: c_noise = ¼·ln σ, embedded as
// TimestepEmbedding(100·c_noise) and added inside every ResBlock.
//
// Weights (see docs/backbone.md for the full table): conv_in [c0, 2C+1, 3, 3]; time_embed.fc1/fc2;
// down.<i>.res.<j>, down.<i>.attn.<j>, down.<i>.downsample; mid.res1, mid.attn, mid.res2; up.<i>.res.<j>,
// up.<i>.attn.<j>, up.<i>.upsample; norm_out; conv_out [C, c0, 3, 3]. Each SpatioTemporalBlock: norm, proj_in,
// spatial_norm/spatial_attn, cross_norm/cross_attn (DecoupledCrossAttention: to_k_mem/to_v_mem are the memory
// weights), ffn, temporal_norm/temporal_attn, proj_out.
#include <optional>
#include <vector>

#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/backbone/conv_blocks.h"
#include "memoryvam/backbone/decoupled_cross_attention.h"
#include "memoryvam/backbone/video_backbone.h"
#include "memoryvam/diffusion/edm.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/embedding.h"
#include "memoryvam/nn/feed_forward.h"

namespace mvam::backbone {

struct SpatioTemporalBlockOptions {
  SpatioTemporalBlockOptions(int64_t channels, int64_t text_dim, int64_t num_heads, int64_t head_dim)
      : channels_(channels), text_dim_(text_dim), num_heads_(num_heads), head_dim_(head_dim) {}
  TORCH_ARG(int64_t, channels);
  TORCH_ARG(int64_t, text_dim);
  TORCH_ARG(int64_t, num_heads);
  TORCH_ARG(int64_t, head_dim);
  TORCH_ARG(int64_t, memory_dim) = 0;
  TORCH_ARG(double, memory_scale) = 1.0;
  TORCH_ARG(int64_t, ffn_mult) = 4;
  TORCH_ARG(int64_t, max_groups) = 32;
};

/// GroupNorm → proj_in → spatial self-attention (h·w tokens per frame) → decoupled text/memory cross-attention
/// → FFN → temporal self-attention (F tokens per position, sinusoidal frame codes) → proj_out, each residual.
class SpatioTemporalBlockImpl : public torch::nn::Cloneable<SpatioTemporalBlockImpl> {
 public:
  explicit SpatioTemporalBlockImpl(const SpatioTemporalBlockOptions& options);
  void reset() override;
  /// x [B·F, C, h, w] (frames of one clip contiguous); text [B, L, D_text], text_mask [B, L];
  /// memory [B, K, d], memory_mask [B, K] (undefined = none / all valid) → [B·F, C, h, w].
  at::Tensor forward(const at::Tensor& x, int64_t num_frames, const VideoConditioning& cond);

  SpatioTemporalBlockOptions options;
  torch::nn::GroupNorm norm{nullptr};
  torch::nn::Linear proj_in{nullptr}, proj_out{nullptr};
  torch::nn::LayerNorm spatial_norm{nullptr}, cross_norm{nullptr}, ffn_norm{nullptr}, temporal_norm{nullptr};
  nn::Attention spatial_attn{nullptr}, temporal_attn{nullptr};
  DecoupledCrossAttention cross_attn{nullptr};
  nn::FeedForward ffn{nullptr};
};
TORCH_MODULE(SpatioTemporalBlock);

struct VideoUNetOptions {
  VideoShape shape;
  /// Level i has base_channels · channel_mult[i] channels; levels − 1 stride-2 downsamplings.
  int64_t base_channels = 32;
  std::vector<int64_t> channel_mult{1, 2};
  int64_t num_res_blocks = 1;
  /// Levels (0-based) whose ResBlocks are each followed by a SpatioTemporalBlock; the middle always has one.
  std::vector<int64_t> attention_levels{1};
  int64_t num_heads = 4;
  /// Width per head; 0 = channels / num_heads at each level (Stable Diffusion's layout).
  int64_t head_dim = 16;
  int64_t ffn_mult = 4;
  int64_t max_groups = 32;
  /// D_text (text_encoder.token_dim).
  int64_t text_dim = 64;
  /// d of G; 0 = no Pathway 1 weights.
  int64_t memory_dim = 0;
  /// s in O = Attn(H, C_text) + s·Attn_mem(H, G).
  double memory_scale = 1.0;
  diffusion::EdmOptions edm;
  /// σ of the one-step feature extraction.
  double feature_sigma = 0.5;
  /// Reads [unet] (context_frames, future_frames, base_channels, channel_mult, num_res_blocks,
  /// attention_levels, num_heads, head_dim, ffn_mult, memory_scale, feature_sigma), [edm], [autoencoder]
  /// (latent_channels, latent size) and [text_encoder].token_dim; memory_dim = recap.dim when `with_memory`.
  static VideoUNetOptions from(const core::Config& cfg, bool with_memory);
  void validate() const;
  int64_t time_embed_dim() const { return 4 * base_channels; }
};

/// The raw UNet pass: the network output for every frame plus the intermediate maps the features use.
struct UNetPass {
  at::Tensor out;                     ///< [B, F, C, h, w] (before EDM combination)
  std::vector<at::Tensor> up_maps;    ///< per decoder level, coarsest first: [B·F, C_l, h_l, w_l]
  at::Tensor mid;                     ///< [B·F, C_mid, h_mid, w_mid]
};

class VideoUNetImpl : public torch::nn::Cloneable<VideoUNetImpl>, public VideoBackbone {
 public:
  explicit VideoUNetImpl(const VideoUNetOptions& options);
  void reset() override;

  /// inputs [B, F, 2C+1, h, w] (see the file comment), c_noise [B] → the raw pass.
  UNetPass forward(const at::Tensor& inputs, const at::Tensor& c_noise, const VideoConditioning& cond);
  /// Builds the [B, F, 2C+1, h, w] input from context [B, r, C, h, w] and already-scaled future [B, H_v, C, h, w].
  at::Tensor assemble_inputs(const at::Tensor& context, const at::Tensor& future_scaled) const;
  /// Changes s in every decoupled cross-attention layer.
  void set_memory_scale(double scale);

  // VideoBackbone
  std::shared_ptr<torch::nn::Module> module() override { return shared_from_this(); }
  std::string kind() const override { return "unet"; }
  VideoShape video_shape() const override { return options.shape; }
  FeatureDims feature_dims() const override;
  bool has_memory() const override { return options.memory_dim > 0; }
  std::vector<at::Tensor> memory_parameters() override;
  std::vector<std::string> memory_parameter_names() override;
  void init_memory_from_text() override;
  VideoLoss loss(const at::Tensor& context, const at::Tensor& future, const VideoConditioning& cond,
                 const NoiseDraw& draw = {}) override;
  at::Tensor denoise(const at::Tensor& context, const at::Tensor& x, const at::Tensor& sigma,
                     const VideoConditioning& cond) override;
  BackboneFeatures features_from_noise(const at::Tensor& context, const VideoConditioning& cond,
                                       const at::Tensor& noise, std::optional<double> sigma = std::nullopt) override;
  at::Tensor sample(const at::Tensor& context, const VideoConditioning& cond,
                    const SampleOptions& options = {}) override;

  VideoUNetOptions options;
  diffusion::EdmPreconditioning precond;
  torch::nn::Conv2d conv_in{nullptr}, conv_out{nullptr};
  nn::TimestepEmbedding time_embed{nullptr};
  torch::nn::ModuleList down{nullptr}, up{nullptr};
  ResBlock mid_res1{nullptr}, mid_res2{nullptr};
  SpatioTemporalBlock mid_attn{nullptr};
  torch::nn::GroupNorm norm_out{nullptr};

 private:
  void check_clip(const at::Tensor& context, const at::Tensor& future, const char* future_name) const;
};
TORCH_MODULE(VideoUNet);

/// Parameters of a VideoUNet with these options, without building it: {total, memory}.
std::pair<int64_t, int64_t> unet_parameter_count(const VideoUNetOptions& options);

}  // namespace mvam::backbone
