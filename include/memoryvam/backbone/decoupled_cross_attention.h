#pragma once
// Pathway 1 for the UNet: IP-Adapter-style decoupled cross-attention (paper Sec. 3.3).
//
//   O = to_out( Attn(Q, K_text, V_text) + s · Attn(Q, K_mem(G), V_mem(G)) )
//
// Q = to_q(H) is shared; the memory branch has its own key/value projections to_k_mem, to_v_mem whose input
// width is the width d of G (memory_dim), initialised from the text projections to_k, to_v (the first
// min(d, D_text) input columns are copied; any further columns keep their default init). With memory_dim = 0
// the module has no memory weights at all; with s = 0, an undefined G or an all-masked G the memory branch is
// skipped, so the output is bit-identical to the text-only attention with the same weights.
//
// Weights: to_q [H·dh, Dq], to_k / to_v [H·dh, D_text], to_k_mem / to_v_mem [H·dh, d], to_out [Dq, H·dh].
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>

namespace mvam::backbone {

struct DecoupledCrossAttentionOptions {
  DecoupledCrossAttentionOptions(int64_t query_dim, int64_t text_dim, int64_t num_heads, int64_t head_dim)
      : query_dim_(query_dim), text_dim_(text_dim), num_heads_(num_heads), head_dim_(head_dim) {}
  TORCH_ARG(int64_t, query_dim);
  TORCH_ARG(int64_t, text_dim);
  TORCH_ARG(int64_t, num_heads);
  TORCH_ARG(int64_t, head_dim);
  /// Width d of the memory tokens G; 0 = no memory branch (the memoryless model).
  TORCH_ARG(int64_t, memory_dim) = 0;
  /// s, the memory branch scale.
  TORCH_ARG(double, memory_scale) = 1.0;
};

class DecoupledCrossAttentionImpl : public torch::nn::Cloneable<DecoupledCrossAttentionImpl> {
 public:
  explicit DecoupledCrossAttentionImpl(const DecoupledCrossAttentionOptions& options);
  void reset() override;

  /// x [B, N, Dq]; text [B, L, D_text] with text_mask [B, L] bool (undefined = all valid);
  /// memory G [B, K, d] (undefined = none) with memory_mask [B, K] bool (undefined = all valid) → [B, N, Dq].
  at::Tensor forward(const at::Tensor& x, const at::Tensor& text, const at::Tensor& text_mask = {},
                     const at::Tensor& memory = {}, const at::Tensor& memory_mask = {});

  /// Copies the text K/V weights into the memory K/V (see the file comment). No-op without a memory branch.
  void init_memory_from_text();
  bool has_memory() const { return options.memory_dim() > 0; }

  DecoupledCrossAttentionOptions options;
  torch::nn::Linear to_q{nullptr}, to_k{nullptr}, to_v{nullptr}, to_k_mem{nullptr}, to_v_mem{nullptr},
      to_out{nullptr};

 private:
  at::Tensor heads(const at::Tensor& t) const;
  at::Tensor merge(const at::Tensor& t) const;
};
TORCH_MODULE(DecoupledCrossAttention);

}  // namespace mvam::backbone
