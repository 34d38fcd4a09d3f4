#pragma once
// The video diffusion transformer (Cosmos family) in latent space, trained with rectified flow (velocity
// target), with Pathway 1 by appending the memory tokens to the text tokens: C = [C_text ; mem_proj(G)].
//
// Input: the same per-frame channels as the UNet ([x_t (C) ; clean context latent (C) ; context flag (1)] for
// F = r + H_v frames), cut into p×p patches (one frame per temporal patch) → patch_embed → + fixed 3-D sinusoidal
// position codes (frame, row, column) → depth × DiTBlock → final adaLN + Linear → velocity per patch. Each
// block: adaLN-Zero (9 modulations from the time embedding) around full spatio-temporal self-attention,
// cross-attention to C and an FFN. Time conditioning: TimestepEmbedding(1000·t).
//
// Weights: patch_embed [D, (2C+1)·p²]; time_embed.fc1/fc2; blocks.<i>.{adaln.proj, self_attn, cross_attn, ffn};
// final_adaln.proj; final_proj [p²·C, D] (zero-initialised); mem_proj [D_text, d] (memory only).
#include <optional>
#include <vector>

#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/backbone/video_backbone.h"
#include "memoryvam/diffusion/rectified_flow.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/embedding.h"
#include "memoryvam/nn/feed_forward.h"

namespace mvam::backbone {

struct DiTBlockOptions {
  DiTBlockOptions(int64_t dim, int64_t text_dim, int64_t num_heads, int64_t head_dim)
      : dim_(dim), text_dim_(text_dim), num_heads_(num_heads), head_dim_(head_dim) {}
  TORCH_ARG(int64_t, dim);
  TORCH_ARG(int64_t, text_dim);
  TORCH_ARG(int64_t, num_heads);
  TORCH_ARG(int64_t, head_dim);
  TORCH_ARG(int64_t, ffn_mult) = 4;
  /// Width of the time embedding fed to adaLN.
  TORCH_ARG(int64_t, cond_dim) = 0;
};

class DiTBlockImpl : public torch::nn::Cloneable<DiTBlockImpl> {
 public:
  explicit DiTBlockImpl(const DiTBlockOptions& options);
  void reset() override;
  /// x [B, N, D]; cond [B, D_cond]; context [B, M, D_text] with mask [B, M] bool (undefined = all valid).
  at::Tensor forward(const at::Tensor& x, const at::Tensor& cond, const at::Tensor& context,
                     const at::Tensor& context_mask);

  DiTBlockOptions options;
  nn::AdaLNModulation adaln{nullptr};
  nn::Attention self_attn{nullptr}, cross_attn{nullptr};
  nn::FeedForward ffn{nullptr};
};
TORCH_MODULE(DiTBlock);

struct VideoDiTOptions {
  VideoShape shape;
  int64_t patch_size = 2;
  int64_t dim = 128;
  int64_t depth = 4;
  int64_t num_heads = 4;
  int64_t head_dim = 32;
  int64_t ffn_mult = 4;
  /// D_text.
  int64_t text_dim = 64;
  /// d of G; 0 = no Pathway 1 weights.
  int64_t memory_dim = 0;
  diffusion::FlowOptions flow;
  /// t of the one-step feature extraction.
  double feature_t = 0.5;
  /// Reads [dit] (context_frames, future_frames, patch_size, dim, depth, num_heads, head_dim, ffn_mult,
  /// feature_t), [flow], [autoencoder], [text_encoder].token_dim; memory_dim = recap.dim when `with_memory`.
  static VideoDiTOptions from(const core::Config& cfg, bool with_memory);
  void validate() const;
  int64_t patches_per_frame() const { return (shape.height / patch_size) * (shape.width / patch_size); }
};

/// The raw DiT pass: velocity for every frame plus every block's tokens.
struct DiTPass {
  at::Tensor out;                   ///< [B, F, C, h, w]
  std::vector<at::Tensor> hidden;   ///< per block [B, F·n_patches, D]
};

class VideoDiTImpl : public torch::nn::Cloneable<VideoDiTImpl>, public VideoBackbone {
 public:
  explicit VideoDiTImpl(const VideoDiTOptions& options);
  void reset() override;

  /// inputs [B, F, 2C+1, h, w], t [B] in [0, 1] → the raw pass.
  DiTPass forward(const at::Tensor& inputs, const at::Tensor& t, const VideoConditioning& cond);
  /// The cross-attention context: [text ; mem_proj(G)] [B, L(+K), D_text] and its mask [B, L(+K)].
  std::pair<at::Tensor, at::Tensor> conditioning_tokens(const VideoConditioning& cond);
  at::Tensor assemble_inputs(const at::Tensor& context, const at::Tensor& future) const;

  // VideoBackbone
  std::shared_ptr<torch::nn::Module> module() override { return shared_from_this(); }
  std::string kind() const override { return "dit"; }
  VideoShape video_shape() const override { return options.shape; }
  FeatureDims feature_dims() const override;
  bool has_memory() const override { return options.memory_dim > 0; }
  std::vector<at::Tensor> memory_parameters() override;
  std::vector<std::string> memory_parameter_names() override;
  void init_memory_from_text() override {}
  VideoLoss loss(const at::Tensor& context, const at::Tensor& future, const VideoConditioning& cond,
                 const NoiseDraw& draw = {}) override;
  /// Returns x0 = x_t − t·v̂ for the future frames.
  at::Tensor denoise(const at::Tensor& context, const at::Tensor& x, const at::Tensor& t,
                     const VideoConditioning& cond) override;
  /// Velocity v̂ of the future frames [B, H_v, C, h, w] at x_t [B, H_v, C, h, w], t [B].
  at::Tensor velocity(const at::Tensor& context, const at::Tensor& x, const at::Tensor& t,
                      const VideoConditioning& cond);
  BackboneFeatures features_from_noise(const at::Tensor& context, const VideoConditioning& cond,
                                       const at::Tensor& noise, std::optional<double> t = std::nullopt) override;
  at::Tensor sample(const at::Tensor& context, const VideoConditioning& cond,
                    const SampleOptions& options = {}) override;

  VideoDiTOptions options;
  torch::nn::Linear patch_embed{nullptr}, final_proj{nullptr}, mem_proj{nullptr};
  nn::TimestepEmbedding time_embed{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  nn::AdaLNModulation final_adaln{nullptr};
  at::Tensor pos_embed;  ///< buffer [F·n_patches, D]
};
TORCH_MODULE(VideoDiT);

/// Parameters of a VideoDiT with these options, without building it: {total, memory}.
std::pair<int64_t, int64_t> dit_parameter_count(const VideoDiTOptions& options);

}  // namespace mvam::backbone
