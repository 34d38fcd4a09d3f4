#pragma once
// Diffusion action head (VPP's GCDenoiser family) for the UNet backbone, with Pathway 2 token input.
//
//   DiffusionActionHeadOptions o = DiffusionActionHeadOptions::from(cfg);   // [action_head]
//   o.obs_dim(384).mem_dim(384).lang_dim(1024).use_memory(true);
//   DiffusionActionHead head(o);
//   ActionCondition c{lang, z_den, recap.tokens, recap.mask, proprio};
//   auto loss = head->loss(actions, c);                 // training: EDM-weighted denoising loss
//   at::Tensor a = head->sample(c, /*seed=*/7);         // inference: [B, H_a, d_a], 10 DDIM steps
//
// Encoder: a transformer over the context tokens [ℓ ; proprio ; G ; Z_den] (Pathway 2 on: Z_obs = [G ; Z_den],
// N_obs = K + N_den; off: G is never read). Decoder: H_a noisy action tokens with adaLN-Zero conditioning on the
// noise level, self-attention, cross-attention to the encoded context, FFN. EDM preconditioning with σ_data:
//   D(x; σ) = c_skip(σ)·x + c_out(σ)·F(c_in(σ)·x, c_noise(σ)).
// The EDM coefficients, the log-logistic σ density, the exponential schedule and the DDIM update are the
// diffusion area's (memoryvam/diffusion/{edm,sampling}.h).
#include <array>
#include <cstdint>
#include <vector>

#include <ATen/core/Generator.h>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/core/config.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/embedding.h"
#include "memoryvam/nn/feed_forward.h"

namespace mvam::policy {

/// What an action decoder is conditioned on. Tensors a decoder does not use may stay undefined.
struct ActionCondition {
  /// ℓ [B, d_lang]: pooled instruction embedding.
  at::Tensor language;
  /// Z_den [B, N_den, D_obs]: Video Former tokens (diffusion head only).
  at::Tensor obs;
  /// G [B, K, d]: memory tokens (read only when Pathway 2 is on).
  at::Tensor memory;
  /// [B, K] bool, true = valid memory token; undefined = all valid.
  at::Tensor memory_mask;
  /// [B, D_prop] normalised proprioception (read only when proprio_dim > 0).
  at::Tensor proprio;
};

/// The encoder's output, computed once per action chunk and reused by every denoising step.
struct EncodedContext {
  at::Tensor tokens;  ///< [B, N_ctx, D]
  at::Tensor mask;    ///< [B, N_ctx] bool, true = valid
  nn::AttentionMask attn_mask;  ///< `mask` as the decoder's cross-attention applies it
  /// Cross-attention keys/values of `tokens` for each decoder layer (projected once per chunk).
  std::vector<nn::KeyValue> kv;
};

/// Loss terms of one training step.
struct ActionLoss {
  at::Tensor loss;   ///< scalar: mean squared error of F against the EDM target (= σ-weighted denoiser loss)
  at::Tensor sigma;  ///< [B] the σ drawn per sample
};

/// [action_head] section; obs_dim / mem_dim / lang_dim / proprio_dim / use_memory are filled by the caller.
struct DiffusionActionHeadOptions {
  /// Width of the Z_den tokens (video_former.dim).
  TORCH_ARG(int64_t, obs_dim) = 384;
  /// Width d of the memory tokens G (recap.dim).
  TORCH_ARG(int64_t, mem_dim) = 384;
  /// Width of the pooled language embedding.
  TORCH_ARG(int64_t, lang_dim) = 1024;
  /// Width D_prop of the proprio vector; 0 = no proprio token.
  TORCH_ARG(int64_t, proprio_dim) = 0;
  /// Largest N_den (rows of the learned position table of the observation tokens).
  TORCH_ARG(int64_t, max_obs_tokens) = 224;
  /// Largest K (rows of the learned position table of the memory tokens).
  TORCH_ARG(int64_t, max_mem_tokens) = 16;
  /// Pathway 2: the encoder sees G.
  TORCH_ARG(bool, use_memory) = true;
  TORCH_ARG(int64_t, action_dim) = 7;
  /// H_a, the action chunk length.
  TORCH_ARG(int64_t, horizon) = 8;
  TORCH_ARG(int64_t, dim) = 384;
  TORCH_ARG(int64_t, num_enc_layers) = 4;
  TORCH_ARG(int64_t, num_dec_layers) = 4;
  TORCH_ARG(int64_t, num_heads) = 8;
  TORCH_ARG(int64_t, head_dim) = 48;
  TORCH_ARG(int64_t, ffn_mult) = 4;
  /// EDM σ_data and the σ range used in training (truncation) and sampling (schedule end points).
  TORCH_ARG(double, sigma_data) = 0.5;
  TORCH_ARG(double, sigma_min) = 0.001;
  TORCH_ARG(double, sigma_max) = 80.0;
  /// Scale of the log-logistic training density (its location is ln σ_data).
  TORCH_ARG(double, sigma_scale) = 0.5;
  /// N_DDIM sampling steps on the exponential schedule.
  TORCH_ARG(int64_t, num_steps) = 10;

 public:
  /// Reads action_head.{action_dim,horizon,dim,num_enc_layers,num_dec_layers,num_heads,head_dim,ffn_mult,
  /// sigma_data,sigma_min,sigma_max,sigma_scale,num_steps,max_obs_tokens,max_mem_tokens}.
  static DiffusionActionHeadOptions from(const core::Config& cfg);
  void validate() const;
};

/// Pre-norm transformer encoder block over the context tokens.
class ContextEncoderLayerImpl : public torch::nn::Cloneable<ContextEncoderLayerImpl> {
 public:
  ContextEncoderLayerImpl(int64_t dim, int64_t num_heads, int64_t head_dim, int64_t ffn_mult);
  void reset() override;
  /// x [B, N, D], mask [B, N] bool → [B, N, D].
  at::Tensor forward(const at::Tensor& x, const at::Tensor& mask);

  int64_t dim, num_heads, head_dim, ffn_mult;
  torch::nn::LayerNorm norm{nullptr};
  nn::Attention attn{nullptr};
  nn::FeedForward ffn{nullptr};
};
TORCH_MODULE(ContextEncoderLayer);

/// One decoder layer's adaLN modulation in the form the layer applies it: for its self-attention, cross-attention
/// and FFN sub-blocks, shift, 1 + scale and gate, each [n, 1, D] (n = B, or 1 shared by every row), so that a
/// sub-block's modulation is one multiply and one add whatever computed it.
struct LayerModulation {
  std::array<at::Tensor, 3> shift, scale1, gate;
  /// Consecutive blocks of `rows` rows, in order (one per sampling step when every step's modulation was computed
  /// in one pass, [steps·rows, 1, D]): one split per tensor instead of a slice per tensor and step.
  std::vector<LayerModulation> split_rows(int64_t rows) const;
};

/// Decoder block: adaLN-Zero(cond) self-attention, cross-attention to a context, FFN.
/// Also used by the flow action transformer (its context differs per layer).
class AdaLNDecoderLayerImpl : public torch::nn::Cloneable<AdaLNDecoderLayerImpl> {
 public:
  AdaLNDecoderLayerImpl(int64_t dim, int64_t context_dim, int64_t num_heads, int64_t head_dim, int64_t ffn_mult);
  void reset() override;
  /// x [B, H_a, D], cond [B, D], context K/V from cross->project_kv([B, M, Dc]), mask [B, M] → [B, H_a, D].
  at::Tensor forward(const at::Tensor& x, const at::Tensor& cond, const nn::KeyValue& context,
                     const at::Tensor& mask);
  /// The modulation of conditions cond [n, D].
  LayerModulation modulate(const at::Tensor& cond);
  /// forward() with the modulation and the context's mask already prepared (n = B, or 1 shared by every row).
  at::Tensor forward_modulated(const at::Tensor& x, const LayerModulation& m, const nn::KeyValue& context,
                               const nn::AttentionMask& mask);

  int64_t dim, context_dim, num_heads, head_dim, ffn_mult;
  nn::AdaLNModulation modulation{nullptr};  ///< 9 chunks: shift/scale/gate × (self, cross, ffn)
  nn::Attention self_attn{nullptr}, cross{nullptr};
  nn::FeedForward ffn{nullptr};
};
TORCH_MODULE(AdaLNDecoderLayer);

/// Per-layer modulations computed for `blocks` blocks of rows at once ([layer] of [blocks·rows, 1, D]) cut into
/// the blocks: [block][layer].
std::vector<std::vector<LayerModulation>> split_modulation_rows(const std::vector<LayerModulation>& all,
                                                                int64_t rows);

class DiffusionActionHeadImpl : public torch::nn::Cloneable<DiffusionActionHeadImpl> {
 public:
  explicit DiffusionActionHeadImpl(const DiffusionActionHeadOptions& options);
  void reset() override;

  /// Encodes the context once: [ℓ ; proprio ; G (Pathway 2) ; Z_den] → EncodedContext [B, N_ctx, D].
  EncodedContext encode(const ActionCondition& cond);
  /// The raw network F: x_in [B, H_a, d_a] (already scaled by c_in), c_noise [B] → [B, H_a, d_a].
  at::Tensor network(const at::Tensor& x_in, const at::Tensor& c_noise, const EncodedContext& ctx);
  /// The preconditioned denoiser D(x; σ): x [B, H_a, d_a], sigma [B] → [B, H_a, d_a].
  at::Tensor denoise(const at::Tensor& x, const at::Tensor& sigma, const EncodedContext& ctx);
  /// Every decoder layer's adaLN modulation for noise levels c_noise [n]: [layer] of [n, 1, D] tensors.
  std::vector<LayerModulation> modulations(const at::Tensor& c_noise);
  /// network() with the modulations given (n = B, or 1 shared by every row).
  at::Tensor network_modulated(const at::Tensor& x_in, const std::vector<LayerModulation>& m,
                               const EncodedContext& ctx);
  /// EDM training loss on clean (normalised) actions [B, H_a, d_a] with σ ~ truncated log-logistic. The context
  /// is encoded once and each chunk is noised noise_samples times (σ and ε per copy; ActionLoss::sigma is
  /// [B·noise_samples], copies of a chunk adjacent).
  ActionLoss loss(const at::Tensor& actions, const ActionCondition& cond,
                  c10::optional<at::Generator> generator = c10::nullopt, int64_t noise_samples = 1);
  /// Deterministic DDIM sampling (N_DDIM steps, exponential schedule) from x = σ_max·ε, ε drawn from `seed`.
  /// Returns normalised actions [B, H_a, d_a].
  at::Tensor sample(const ActionCondition& cond, uint64_t seed);
  /// The same, starting from a given noise ε [B, H_a, d_a] (tests, reproducibility across batch layouts).
  at::Tensor sample_from(const ActionCondition& cond, const at::Tensor& noise);

  DiffusionActionHeadOptions options;
  torch::nn::Linear lang_proj{nullptr}, proprio_proj{nullptr}, mem_proj{nullptr}, obs_proj{nullptr};
  at::Tensor type_embedding;  ///< [4, D]: language, proprio, memory, observation
  at::Tensor obs_pos, mem_pos, action_pos;  ///< [max_obs_tokens, D], [max_mem_tokens, D], [H_a, D]
  torch::nn::ModuleList encoder{nullptr}, decoder{nullptr};
  torch::nn::LayerNorm encoder_norm{nullptr}, out_norm{nullptr};
  nn::TimestepEmbedding noise_embedding{nullptr};
  torch::nn::Linear action_in{nullptr}, action_out{nullptr};
};
TORCH_MODULE(DiffusionActionHead);

}  // namespace mvam::policy
