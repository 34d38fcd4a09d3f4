#pragma once
// Cue Gate (paper Sec. 3.3, Appendix A.4): the probability q(F_vis, G, ℓ) that the task is complete; the episode
// stops when q ≥ τ.
//
//   v = vis_proj(vis_norm(detach(vis)))          [B, d_gate]   pooled visual features d_vis
//   m = mem_proj(mem_norm(mean_K(G)))            [B, d_gate]   mean-pooled memory (zeros where G's mask is false)
//   l = lang_proj(lang_norm(lang))               [B, d_gate]   language embedding d_lang
//   logit = fc2(GELU(fc1(head_norm([v; m; l]))))  [B]          fc1: 3·d_gate → d_gate, fc2: d_gate → 1
//   q = sigmoid(logit)
//
// Weight names: vis_norm, mem_norm, lang_norm, head_norm (.weight/.bias), vis_proj, mem_proj, lang_proj,
// fc1, fc2 (.weight/.bias).
//
// Loss: BCE with y = 1 on the final w_eos frames of each episode. Positives are up-weighted by m_eos by
// WEIGHTING, not re-sampling: L = Σ w_i·BCE_i / Σ w_i with w = m_eos for positives, 1 otherwise, which equals
// the plain mean BCE over a batch where every positive appears m_eos times (tested). Data samplers must
// therefore NOT also over-sample final frames.
#include <cstdint>

#include <torch/nn/cloneable.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/memory/memory_config.h"

namespace mvam::memory {

struct CueGateOutput {
  /// logits [B]
  at::Tensor logits;
  /// prob [B] = sigmoid(logits)
  at::Tensor prob;
};

/// Labels of frames `step` [B] int64 (0-based) in episodes of `episode_length` [B] int64:
/// 1 where step ≥ episode_length − w_eos, else 0. Float [B].
at::Tensor eos_labels(const at::Tensor& step, const at::Tensor& episode_length, int64_t w_eos);

/// Per-sample weights [B]: m_eos where labels = 1, 1 otherwise.
at::Tensor eos_weights(const at::Tensor& labels, double m_eos);

/// Σ w·BCE(logits, labels) / Σ w with w = eos_weights(labels, m_eos). logits/labels [B].
at::Tensor cue_gate_loss(const at::Tensor& logits, const at::Tensor& labels, double m_eos);

class CueGateImpl : public torch::nn::Cloneable<CueGateImpl> {
 public:
  explicit CueGateImpl(const CueGateOptions& options);
  void reset() override;

  /// vis [B, d_vis] (detached inside), G [B, K, d_mem], lang [B, d_lang]; memory_mask [B, K] bool or undefined
  /// (rows whose mask is all false contribute a zero memory vector).
  CueGateOutput forward(const at::Tensor& vis, const at::Tensor& G, const at::Tensor& lang,
                        const at::Tensor& memory_mask = {});
  /// True where prob ≥ tau.
  at::Tensor should_stop(const CueGateOutput& out) const;

  CueGateOptions options;
  torch::nn::LayerNorm vis_norm{nullptr}, mem_norm{nullptr}, lang_norm{nullptr}, head_norm{nullptr};
  torch::nn::Linear vis_proj{nullptr}, mem_proj{nullptr}, lang_proj{nullptr}, fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(CueGate);

}  // namespace mvam::memory
