#include "memoryvam/nn/attention.h"

#include <cmath>
#include <limits>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/fused_attention.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::nn {

AttentionMask AttentionMask::from(const at::Tensor& mask) {
  AttentionMask m;
  if (!mask.defined()) return m;
  check_dim(mask, 2, "attention mask [B, M]");
  const at::Tensor valid = mask.to(torch::kBool).view({mask.size(0), 1, 1, mask.size(1)});
  m.bias = torch::zeros(valid.sizes(), valid.options().dtype(torch::kFloat))
               .masked_fill_(valid.logical_not(), -std::numeric_limits<float>::infinity());
  // A row without a valid key would get NaN from a softmax over −inf only; it attends to nothing instead.
  m.rows_with_keys = valid.any(-1, /*keepdim=*/true);  // [B, 1, 1, 1]
  return m;
}

AttentionMask AttentionMask::reused() const {
  AttentionMask m = *this;
  if (m.rows_with_keys.defined() && m.rows_with_keys.all().item<bool>()) m.rows_with_keys = at::Tensor();
  return m;
}

AttentionMask AttentionMask::repeat_rows(int64_t n) const {
  if (n == 1 || !defined()) return *this;
  AttentionMask m;
  m.bias = bias.repeat_interleave(n, 0);
  if (rows_with_keys.defined()) m.rows_with_keys = rows_with_keys.repeat_interleave(n, 0);
  return m;
}

at::Tensor reference_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                               const AttentionMask& mask) {
  const double scale = 1.0 / std::sqrt(static_cast<double>(q.size(-1)));
  at::Tensor scores = torch::matmul(q, k.transpose(-2, -1)) * scale;  // [B, H, N, M]
  if (!mask.defined()) return torch::matmul(torch::softmax(scores, -1), v);
  check_shape(mask.bias, {q.size(0), 1, 1, k.size(2)}, "attention mask bias [B, 1, 1, M]");
  at::Tensor attn = torch::softmax(scores + mask.bias.to(scores.scalar_type()), -1);
  if (mask.rows_with_keys.defined()) attn = torch::where(mask.rows_with_keys, attn, torch::zeros_like(attn));
  return torch::matmul(attn, v);
}

at::Tensor scaled_dot_product_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                        const AttentionMask& mask) {
  // Inference on the CPU takes the fused kernel; training (and every other device) the reference products.
  const std::vector<KeyBlock> blocks{{k, v, mask.bias}};
  if (!fused_attention_applies(q, blocks)) return reference_attention(q, k, v, mask);
  if (mask.defined()) check_shape(mask.bias, {q.size(0), 1, 1, k.size(2)}, "attention mask bias [B, 1, 1, M]");
  return fused_attention(q, blocks);
}

at::Tensor scaled_dot_product_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                        const at::Tensor& mask) {
  if (mask.defined()) check_shape(mask, {q.size(0), k.size(2)}, "attention mask");
  return scaled_dot_product_attention(q, k, v, AttentionMask::from(mask));
}

AttentionImpl::AttentionImpl(const AttentionOptions& options_) : options(options_) { reset(); }

void AttentionImpl::reset() {
  if (options.query_dim() <= 0 || options.num_heads() <= 0 || options.head_dim() <= 0)
    throw Error("AttentionOptions: query_dim, num_heads and head_dim must be positive");
  const int64_t inner = options.num_heads() * options.head_dim();
  const int64_t ctx = options.context_dim() > 0 ? options.context_dim() : options.query_dim();
  const int64_t out = options.out_dim() > 0 ? options.out_dim() : options.query_dim();
  to_q = register_module("to_q", torch::nn::Linear(torch::nn::LinearOptions(options.query_dim(), inner).bias(options.bias())));
  to_k = register_module("to_k", torch::nn::Linear(torch::nn::LinearOptions(ctx, inner).bias(options.bias())));
  to_v = register_module("to_v", torch::nn::Linear(torch::nn::LinearOptions(ctx, inner).bias(options.bias())));
  to_out = register_module("to_out", torch::nn::Linear(torch::nn::LinearOptions(inner, out).bias(options.out_bias())));
}

at::Tensor AttentionImpl::split_heads(const at::Tensor& t) const {
  return t.view({t.size(0), t.size(1), options.num_heads(), options.head_dim()}).transpose(1, 2);
}

KeyValue AttentionImpl::project_kv(const at::Tensor& context) {
  const int64_t ctx = options.context_dim() > 0 ? options.context_dim() : options.query_dim();
  check_shape(context, {-1, -1, ctx}, "attention context");
  return {split_heads(linear(to_k, context)), split_heads(linear(to_v, context))};
}

at::Tensor AttentionImpl::attend(const at::Tensor& x, const KeyValue& kv, const at::Tensor& mask) {
  if (mask.defined()) check_shape(mask, {x.size(0), kv.k.size(2)}, "attention mask");
  return attend(x, kv, AttentionMask::from(mask));
}

at::Tensor AttentionImpl::attend(const at::Tensor& x, const KeyValue& kv, const AttentionMask& mask) {
  check_shape(x, {-1, -1, options.query_dim()}, "attention query input");
  const at::Tensor q = split_heads(linear(to_q, x));
  at::Tensor o = scaled_dot_product_attention(q, kv.k, kv.v, mask);  // [B, H, N, dh]
  o = o.transpose(1, 2).reshape({x.size(0), x.size(1), options.num_heads() * options.head_dim()});
  return linear(to_out, o);
}

at::Tensor AttentionImpl::forward(const at::Tensor& x, const at::Tensor& context, const at::Tensor& mask) {
  return attend(x, project_kv(context.defined() ? context : x), mask);
}

}  // namespace mvam::nn
