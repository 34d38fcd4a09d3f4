#include "memoryvam/memory/cue_gate.h"

#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::memory {

at::Tensor eos_labels(const at::Tensor& step, const at::Tensor& episode_length, int64_t w_eos) {
  check_dim(step, 1, "eos step");
  check_shape(episode_length, {step.size(0)}, "eos episode_length");
  if (w_eos <= 0) throw Error("eos_labels: w_eos must be positive");
  if ((step < 0).any().item<bool>() || (step >= episode_length).any().item<bool>())
    throw Error("eos_labels: every step must lie in [0, episode_length)");
  return (step >= episode_length - w_eos).to(torch::kFloat);
}

at::Tensor eos_weights(const at::Tensor& labels, double m_eos) { return 1.0 + (m_eos - 1.0) * labels; }

at::Tensor cue_gate_loss(const at::Tensor& logits, const at::Tensor& labels, double m_eos) {
  check_dim(logits, 1, "cue gate logits");
  check_shape(labels, {logits.size(0)}, "cue gate labels");
  if (m_eos < 1.0) throw Error("cue_gate_loss: m_eos must be >= 1");
  // Weighted BCE, normalised by the total weight (= plain BCE with each positive repeated m_eos times).
  const at::Tensor y = labels.to(logits.dtype());
  const at::Tensor w = eos_weights(y, m_eos);
  const at::Tensor bce = torch::binary_cross_entropy_with_logits(logits, y, {}, {}, at::Reduction::None);
  return (w * bce).sum() / core::shard_normaliser(w.sum());
}

CueGateImpl::CueGateImpl(const CueGateOptions& options_) : options(options_) { reset(); }

void CueGateImpl::reset() {
  options.validate();
  const int64_t g = options.d_gate();
  auto ln = [](int64_t d) { return torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})); };
  vis_norm = register_module("vis_norm", ln(options.d_vis()));
  vis_proj = register_module("vis_proj", torch::nn::Linear(options.d_vis(), g));
  mem_norm = register_module("mem_norm", ln(options.d_mem()));
  mem_proj = register_module("mem_proj", torch::nn::Linear(options.d_mem(), g));
  lang_norm = register_module("lang_norm", ln(options.d_lang()));
  lang_proj = register_module("lang_proj", torch::nn::Linear(options.d_lang(), g));
  head_norm = register_module("head_norm", ln(3 * g));
  fc1 = register_module("fc1", torch::nn::Linear(3 * g, g));
  fc2 = register_module("fc2", torch::nn::Linear(g, 1));
}

CueGateOutput CueGateImpl::forward(const at::Tensor& vis, const at::Tensor& G, const at::Tensor& lang,
                                   const at::Tensor& memory_mask) {
  const int64_t B = vis.size(0);
  check_shape(vis, {B, options.d_vis()}, "cue gate vis");
  check_shape(G, {B, -1, options.d_mem()}, "cue gate G");
  check_shape(lang, {B, options.d_lang()}, "cue gate lang");
  // Mean-pooled memory; a row without memory contributes zeros.
  at::Tensor pooled = G.mean(1);
  if (memory_mask.defined()) {
    check_shape(memory_mask, {B, G.size(1)}, "cue gate memory mask");
    const at::Tensor m = memory_mask.to(G.dtype()).unsqueeze(-1);  // [B, K, 1]
    pooled = (G * m).sum(1) / m.sum(1).clamp_min(1.0);
  }
  // Visual features are detached: the gate's loss never reaches the backbone.
  const at::Tensor v = nn::linear(vis_proj, vis_norm(vis.detach()));
  const at::Tensor m = nn::linear(mem_proj, mem_norm(pooled));
  const at::Tensor l = nn::linear(lang_proj, lang_norm(lang));
  const at::Tensor h = nn::linear(fc2, torch::gelu(nn::linear(fc1, head_norm(torch::cat({v, m, l}, 1)))));
  CueGateOutput out;
  out.logits = h.squeeze(-1);
  out.prob = torch::sigmoid(out.logits);
  return out;
}

at::Tensor CueGateImpl::should_stop(const CueGateOutput& out) const { return out.prob >= options.tau(); }

}  // namespace mvam::memory
