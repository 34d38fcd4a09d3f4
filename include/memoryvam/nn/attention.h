#pragma once
// Multi-head attention used throughout memoryvam (self-, cross-, and Perceiver-style attention).
//
//   mvam::nn::Attention attn(mvam::nn::AttentionOptions(/*query_dim=*/384, /*num_heads=*/8, /*head_dim=*/64)
//                                .context_dim(512));
//   auto y = attn(x, context, mask);   // x [B, N, Dq], context [B, M, Dc], mask [B, M] bool (true = attend)
//
// Weights: to_q [H*dh, Dq], to_k / to_v [H*dh, Dc], to_out [Dout, H*dh] (+ biases when bias(true)).
// Streaming callers project keys/values once with project_kv() and reuse them with attend().
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>

namespace mvam::nn {

/// A key mask in the form the attention applies it, made once for every query that reads the same keys (a
/// sampler's steps and layers): an additive score bias, 0 for a valid key and −inf for a masked one, and which rows
/// have a valid key at all. Adding 0 or −inf gives the scores that masked_fill gives, so both forms are equal bit
/// for bit.
struct AttentionMask {
  /// From mask [B, M] (bool, or 0/1; true = attend); an undefined mask gives an undefined (empty) AttentionMask.
  static AttentionMask from(const at::Tensor& mask);
  /// The same mask for many attentions to read (a sampler's steps): one host read drops the empty-row guard when
  /// every row has a valid key (on a GPU the read waits for the device, so it is made once, not per call).
  AttentionMask reused() const;
  /// Each row repeated n times, copies adjacent (like repeat_interleave on the mask).
  AttentionMask repeat_rows(int64_t n) const;
  bool defined() const { return bias.defined(); }

  at::Tensor bias;            ///< [B, 1, 1, M] float: 0 or −inf
  at::Tensor rows_with_keys;  ///< [B, 1, 1, 1] bool; undefined when reused() saw every row with a valid key
};

/// softmax(q kᵀ / √dh) v over heads. q [B, H, N, dh], k/v [B, H, M, dh], mask [B, M] bool or undefined.
/// Rows whose keys are all masked out return zeros rather than NaN. Without a gradient to record on the CPU this
/// is nn::fused_attention (equal to the reference to float rounding); otherwise reference_attention.
at::Tensor scaled_dot_product_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                        const at::Tensor& mask = {});
/// The same with the mask already prepared.
at::Tensor scaled_dot_product_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                        const AttentionMask& mask);

/// The reference computation: matrix products around a softmax, recording autograd, on any device.
at::Tensor reference_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                               const AttentionMask& mask = {});

/// Keys and values already split into heads: [B, H, M, dh] each.
struct KeyValue {
  at::Tensor k, v;
};

struct AttentionOptions {
  AttentionOptions(int64_t query_dim, int64_t num_heads, int64_t head_dim)
      : query_dim_(query_dim), num_heads_(num_heads), head_dim_(head_dim) {}
  TORCH_ARG(int64_t, query_dim);
  /// Width of the context tokens; 0 means query_dim.
  TORCH_ARG(int64_t, context_dim) = 0;
  TORCH_ARG(int64_t, num_heads);
  TORCH_ARG(int64_t, head_dim);
  /// Width of the output; 0 means query_dim.
  TORCH_ARG(int64_t, out_dim) = 0;
  /// Biases on the q/k/v projections (the output projection follows out_bias).
  TORCH_ARG(bool, bias) = false;
  TORCH_ARG(bool, out_bias) = false;
};

class AttentionImpl : public torch::nn::Cloneable<AttentionImpl> {
 public:
  explicit AttentionImpl(const AttentionOptions& options);
  void reset() override;

  /// x [B, N, Dq]; context [B, M, Dc] (undefined: self-attention on x); mask [B, M] bool, true = valid.
  /// Returns [B, N, Dout].
  at::Tensor forward(const at::Tensor& x, const at::Tensor& context = {}, const at::Tensor& mask = {});

  /// Projects context [B, M, Dc] to keys and values [B, H, M, dh].
  KeyValue project_kv(const at::Tensor& context);
  /// Attends x [B, N, Dq] to already-projected keys/values; mask [B, M] bool or undefined. Returns [B, N, Dout].
  at::Tensor attend(const at::Tensor& x, const KeyValue& kv, const at::Tensor& mask = {});
  at::Tensor attend(const at::Tensor& x, const KeyValue& kv, const AttentionMask& mask);

  /// Splits [B, M, H*dh] into [B, H, M, dh].
  at::Tensor split_heads(const at::Tensor& t) const;

  AttentionOptions options;
  torch::nn::Linear to_q{nullptr}, to_k{nullptr}, to_v{nullptr}, to_out{nullptr};
};
TORCH_MODULE(Attention);

}  // namespace mvam::nn
