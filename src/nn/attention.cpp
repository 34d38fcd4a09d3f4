#include "memoryvam/nn/attention.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::nn {

at::Tensor scaled_dot_product_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                        const at::Tensor& mask) {
  const double scale = 1.0 / std::sqrt(static_cast<double>(q.size(-1)));
  at::Tensor scores = torch::matmul(q, k.transpose(-2, -1)) * scale;  // [B, H, N, M]
  if (!mask.defined()) return torch::matmul(torch::softmax(scores, -1), v);
  check_shape(mask, {q.size(0), k.size(2)}, "attention mask");
  const at::Tensor valid = mask.to(torch::kBool).view({mask.size(0), 1, 1, mask.size(1)});
  scores = scores.masked_fill(valid.logical_not(), -std::numeric_limits<float>::infinity());
  at::Tensor attn = torch::softmax(scores, -1);
  // A query with no valid key would get NaN from softmax over all -inf; it attends to nothing instead.
  const at::Tensor any_valid = valid.any(-1, /*keepdim=*/true);  // [B, 1, 1, 1]
  attn = torch::where(any_valid, attn, torch::zeros_like(attn));
  return torch::matmul(attn, v);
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
  return {split_heads(to_k(context)), split_heads(to_v(context))};
}

at::Tensor AttentionImpl::attend(const at::Tensor& x, const KeyValue& kv, const at::Tensor& mask) {
  check_shape(x, {-1, -1, options.query_dim()}, "attention query input");
  const at::Tensor q = split_heads(to_q(x));
  at::Tensor o = scaled_dot_product_attention(q, kv.k, kv.v, mask);  // [B, H, N, dh]
  o = o.transpose(1, 2).reshape({x.size(0), x.size(1), options.num_heads() * options.head_dim()});
  return to_out(o);
}

at::Tensor AttentionImpl::forward(const at::Tensor& x, const at::Tensor& context, const at::Tensor& mask) {
  return attend(x, project_kv(context.defined() ? context : x), mask);
}

}  // namespace mvam::nn
