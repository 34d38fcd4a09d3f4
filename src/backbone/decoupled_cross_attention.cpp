#include "memoryvam/backbone/decoupled_cross_attention.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::backbone {

DecoupledCrossAttentionImpl::DecoupledCrossAttentionImpl(const DecoupledCrossAttentionOptions& options_)
    : options(options_) {
  reset();
}

void DecoupledCrossAttentionImpl::reset() {
  const auto& o = options;
  if (o.query_dim() <= 0 || o.text_dim() <= 0 || o.num_heads() <= 0 || o.head_dim() <= 0 || o.memory_dim() < 0)
    throw Error("DecoupledCrossAttentionOptions: sizes must be positive (memory_dim ≥ 0)");
  const int64_t inner = o.num_heads() * o.head_dim();
  auto lin = [](int64_t i, int64_t n) { return torch::nn::Linear(torch::nn::LinearOptions(i, n).bias(false)); };
  to_q = register_module("to_q", lin(o.query_dim(), inner));
  to_k = register_module("to_k", lin(o.text_dim(), inner));
  to_v = register_module("to_v", lin(o.text_dim(), inner));
  if (o.memory_dim() > 0) {
    to_k_mem = register_module("to_k_mem", lin(o.memory_dim(), inner));
    to_v_mem = register_module("to_v_mem", lin(o.memory_dim(), inner));
    init_memory_from_text();
  }
  to_out = register_module("to_out", torch::nn::Linear(inner, o.query_dim()));
}

void DecoupledCrossAttentionImpl::init_memory_from_text() {
  if (!has_memory()) return;
  // IP-Adapter initialises the image K/V from the text K/V; widths may differ, so copy the shared columns.
  torch::NoGradGuard no_grad;
  const int64_t n = std::min(options.memory_dim(), options.text_dim());
  to_k_mem->weight.narrow(1, 0, n).copy_(to_k->weight.narrow(1, 0, n));
  to_v_mem->weight.narrow(1, 0, n).copy_(to_v->weight.narrow(1, 0, n));
}

at::Tensor DecoupledCrossAttentionImpl::heads(const at::Tensor& t) const {
  return t.view({t.size(0), t.size(1), options.num_heads(), options.head_dim()}).transpose(1, 2);
}

at::Tensor DecoupledCrossAttentionImpl::merge(const at::Tensor& t) const {
  return t.transpose(1, 2).reshape({t.size(0), t.size(2), options.num_heads() * options.head_dim()});
}

at::Tensor DecoupledCrossAttentionImpl::forward(const at::Tensor& x, const at::Tensor& text,
                                                const at::Tensor& text_mask, const at::Tensor& memory,
                                                const at::Tensor& memory_mask) {
  check_shape(x, {-1, -1, options.query_dim()}, "cross-attention query input");
  check_shape(text, {x.size(0), -1, options.text_dim()}, "text tokens");
  const at::Tensor q = heads(nn::linear(to_q, x));
  at::Tensor o = nn::scaled_dot_product_attention(q, heads(nn::linear(to_k, text)), heads(nn::linear(to_v, text)), text_mask);
  // The memory branch: skipped (not multiplied by zero) when it cannot contribute, so the output is identical.
  const bool use_memory = has_memory() && memory.defined() && options.memory_scale() != 0.0 &&
                          (!memory_mask.defined() || memory_mask.any().item<bool>());
  if (use_memory) {
    check_shape(memory, {x.size(0), -1, options.memory_dim()}, "memory tokens G");
    if (memory_mask.defined()) check_shape(memory_mask, {x.size(0), memory.size(1)}, "memory mask");
    o = o + options.memory_scale() *
                nn::scaled_dot_product_attention(q, heads(nn::linear(to_k_mem, memory)), heads(nn::linear(to_v_mem, memory)), memory_mask);
  }
  return nn::linear(to_out, merge(o));
}

}  // namespace mvam::backbone
