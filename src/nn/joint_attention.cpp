#include "memoryvam/nn/joint_attention.h"

#include <cmath>
#include <limits>

#include <torch/torch.h>

#include "memoryvam/core/shape.h"
#include "memoryvam/nn/fused_attention.h"

namespace mvam::nn {

at::Tensor joint_attention(const at::Tensor& q, const KeyValue& first, const at::Tensor& first_mask,
                           const KeyValue& second) {
  const int64_t B = q.size(0), H = q.size(1), dh = q.size(3);
  check_shape(first.k, {B, H, -1, dh}, "joint attention first keys");
  check_shape(second.k, {B, H, -1, dh}, "joint attention second keys");
  const int64_t M1 = first.k.size(2);
  if (first_mask.defined()) check_shape(first_mask, {B, M1}, "joint attention first mask");
  // Inference on the CPU: both sets are blocks of one fused softmax (nn/fused_attention.h).
  // (The mask is true/false here whatever its type; a float block mask would be read as an additive bias.)
  const at::Tensor keep = first_mask.defined() ? first_mask.to(torch::kBool) : at::Tensor();
  const std::vector<KeyBlock> blocks{{first.k, first.v, keep}, {second.k, second.v, {}}};
  if (fused_attention_applies(q, blocks)) return fused_attention(q, blocks);
  // Scale q rather than the scores: [N, dh] per head instead of [N, M₁ + M₂].
  const at::Tensor qs = q * (1.0 / std::sqrt(static_cast<double>(dh)));
  at::Tensor s1 = torch::matmul(qs, first.k.transpose(-2, -1));  // [B, H, N, M₁]
  if (first_mask.defined()) {
    s1 = s1.masked_fill(first_mask.to(torch::kBool).logical_not().view({B, 1, 1, M1}),
                        -std::numeric_limits<float>::infinity());
  }
  const at::Tensor s2 = torch::matmul(qs, second.k.transpose(-2, -1));  // [B, H, N, M₂]
  const at::Tensor a = torch::softmax(torch::cat({s1, s2}, -1), -1);
  return torch::matmul(a.narrow(-1, 0, M1), first.v) + torch::matmul(a.narrow(-1, M1, a.size(-1) - M1), second.v);
}

}  // namespace mvam::nn
