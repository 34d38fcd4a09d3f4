#pragma once
// Cross-attention action transformer for the DiT backbone (MimicVideo-style, flow matching).
//
//   FlowActionTransformerOptions o = FlowActionTransformerOptions::from(cfg);   // [action_transformer]
//   o.vis_dim(1024).mem_dim(1024).lang_dim(1024).use_memory(true);
//   FlowActionTransformer fat(o);
//   FlowCondition c{features.layer_tokens, {}, recap.tokens, recap.mask, lang, proprio};
//   auto loss = fat->loss(actions, c);          // rectified-flow velocity loss
//   at::Tensor a = fat->sample(c, /*seed=*/7);  // [B, H_a, d_a], Euler steps from t = 1 (noise) to 0
//
// Layer n self-attends over the H_a action tokens (adaLN-Zero on flow time + language + proprio), then
// cross-attends to C_act^(n) = [C_vis^(n) ; ρ_n(G)]: the backbone's layer-n visual tokens with the memory tokens
// mapped into that layer's token width by a layer-specific projection ρ_n (Pathway 2 off: C_vis^(n) only).
// With L_b backbone layers and L decoder layers, decoder layer n reads backbone layer ⌊n·L_b / L⌋.
#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Generator.h>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/core/config.h"
#include "memoryvam/policy/diffusion_action_head.h"

namespace mvam::policy {

/// Conditioning of the flow action transformer.
struct FlowCondition {
  /// C_vis^(l) [B, N_l, D_vis] for each backbone layer l (at least one).
  std::vector<at::Tensor> layer_tokens;
  /// [B, N_l] bool per layer, or empty = all valid.
  std::vector<at::Tensor> layer_masks;
  /// G [B, K, d] (read only when Pathway 2 is on) and its mask [B, K] bool (undefined = all valid).
  at::Tensor memory, memory_mask;
  /// ℓ [B, d_lang].
  at::Tensor language;
  /// [B, D_prop] normalised proprio (read only when proprio_dim > 0).
  at::Tensor proprio;
};

/// [action_transformer] section; vis_dim / mem_dim / lang_dim / proprio_dim / use_memory are filled by the caller.
struct FlowActionTransformerOptions {
  /// Width D_vis of the backbone's layer tokens.
  TORCH_ARG(int64_t, vis_dim) = 1024;
  TORCH_ARG(int64_t, mem_dim) = 1024;
  TORCH_ARG(int64_t, lang_dim) = 1024;
  TORCH_ARG(int64_t, proprio_dim) = 0;
  TORCH_ARG(bool, use_memory) = true;
  TORCH_ARG(int64_t, action_dim) = 7;
  TORCH_ARG(int64_t, horizon) = 8;
  TORCH_ARG(int64_t, dim) = 512;
  TORCH_ARG(int64_t, num_layers) = 8;
  TORCH_ARG(int64_t, num_heads) = 8;
  TORCH_ARG(int64_t, head_dim) = 64;
  TORCH_ARG(int64_t, ffn_mult) = 4;
  /// Euler steps of the flow ODE at inference.
  TORCH_ARG(int64_t, num_steps) = 10;
  /// Training times: "uniform" or "logit_normal" (diffusion::sample_flow_time).
  TORCH_ARG(std::string, time_sampling) = "uniform";

 public:
  /// Reads action_transformer.{action_dim,horizon,dim,num_layers,num_heads,head_dim,ffn_mult,num_steps,
  /// time_sampling}.
  static FlowActionTransformerOptions from(const core::Config& cfg);
  void validate() const;
};

class FlowActionTransformerImpl : public torch::nn::Cloneable<FlowActionTransformerImpl> {
 public:
  explicit FlowActionTransformerImpl(const FlowActionTransformerOptions& options);
  void reset() override;

  /// Per-layer keys/values of [C_vis^(n) ; ρ_n(G)] and their masks, computed once per action chunk.
  struct LayerContexts {
    std::vector<nn::KeyValue> kv;
    std::vector<nn::AttentionMask> mask;  ///< of [B, M_n] bool, as the cross-attention applies it
    at::Tensor static_cond;        ///< [B, D]: language + proprio part of the adaLN condition
  };
  LayerContexts prepare(const FlowCondition& cond);
  /// Velocity v(x_t, t): x_t [B, H_a, d_a], t [B] in [0, 1] → [B, H_a, d_a].
  at::Tensor velocity(const at::Tensor& x_t, const at::Tensor& t, const LayerContexts& ctx);
  /// velocity() with every layer's adaLN modulation given (AdaLNDecoderLayer::modulate, n = B).
  at::Tensor velocity_modulated(const at::Tensor& x_t, const std::vector<LayerModulation>& m,
                                const LayerContexts& ctx);
  /// Flow-matching loss on clean (normalised) actions [B, H_a, d_a] (diffusion/rectified_flow.h convention:
  /// x_t = (1 − t)·a + t·ε, target ε − a), t drawn as time_sampling says.
  /// The context is prepared once and each chunk is noised noise_samples times (copies adjacent).
  ActionLoss loss(const at::Tensor& actions, const FlowCondition& cond,
                  c10::optional<at::Generator> generator = c10::nullopt, int64_t noise_samples = 1);
  /// Euler integration (diffusion::sample_flow_euler) from ε (drawn from `seed`) at t = 1 to t = 0.
  at::Tensor sample(const FlowCondition& cond, uint64_t seed);
  at::Tensor sample_from(const FlowCondition& cond, const at::Tensor& noise);

  FlowActionTransformerOptions options;
  torch::nn::Linear lang_proj{nullptr}, proprio_proj{nullptr}, action_in{nullptr}, action_out{nullptr};
  /// ρ_n: one Linear(d → D_vis) per layer (only when Pathway 2 is on).
  torch::nn::ModuleList memory_proj{nullptr};
  torch::nn::ModuleList layers{nullptr};
  nn::TimestepEmbedding time_embedding{nullptr};
  torch::nn::LayerNorm out_norm{nullptr};
  at::Tensor action_pos;  ///< [H_a, D]
};
TORCH_MODULE(FlowActionTransformer);

}  // namespace mvam::policy
