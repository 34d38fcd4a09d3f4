#include "memoryvam/memory/recon_decoder.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::memory {

ReconTargets recon_targets(const at::Tensor& x_in, const at::Tensor& mask) {
  // Frames with several tokens are reconstructed through their mean token.
  const at::Tensor x = x_in.dim() == 4 ? x_in.mean(2) : x_in;
  check_dim(x, 3, "recon x");
  const int64_t B = x.size(0), M = x.size(1);
  check_shape(mask, {B, M}, "recon mask");
  if (M < 2) throw Error("recon_targets: need at least 2 history slots, got " + std::to_string(M));
  const at::Tensor m = mask.to(torch::kBool);
  // Padded slots are zeroed so their (masked-out) pairs hold finite values.
  const at::Tensor xz = x.masked_fill(m.logical_not().unsqueeze(-1), 0.0);
  ReconTargets t;
  t.x_prev = xz.narrow(1, 0, M - 1);
  t.delta = xz.narrow(1, 1, M - 1) - t.x_prev;
  t.mask = m.narrow(1, 0, M - 1).logical_and(m.narrow(1, 1, M - 1));
  return t;
}

at::Tensor recon_loss(const at::Tensor& pred, const at::Tensor& delta, const at::Tensor& mask) {
  check_dim(pred, 3, "recon prediction");
  check_shape(delta, {pred.size(0), pred.size(1), pred.size(2)}, "recon target delta");
  check_shape(mask, {pred.size(0), pred.size(1)}, "recon pair mask");
  // Squared L2 per pair, averaged over the valid pairs only.
  const at::Tensor m = mask.to(pred.dtype());
  const at::Tensor per_pair = (pred - delta).pow(2).sum(-1);  // [B, M−1]
  const at::Tensor n = m.sum();
  return (per_pair * m).sum() / n.clamp_min(1.0);
}

ReconDecoderImpl::ReconDecoderImpl(const ReconOptions& options_) : options(options_) { reset(); }

void ReconDecoderImpl::reset() {
  options.validate();
  const int64_t d = options.dim();
  in_proj = register_module("in_proj", torch::nn::Linear(options.d_clip(), d));
  norm_query = register_module("norm_query", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  norm_memory = register_module("norm_memory", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  attn = register_module("attn", nn::Attention(nn::AttentionOptions(d, options.num_heads(), options.head_dim())
                                                   .context_dim(d).bias(false).out_bias(false)));
  ff = register_module("ff", nn::FeedForward(nn::FeedForwardOptions(d, options.ffn_mult()).pre_norm(true)));
  norm_out = register_module("norm_out", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  out_proj = register_module("out_proj", torch::nn::Linear(d, options.d_clip()));
}

at::Tensor ReconDecoderImpl::forward(const at::Tensor& G, const at::Tensor& x_prev, const at::Tensor& memory_mask) {
  const int64_t B = G.size(0);
  check_shape(G, {B, -1, options.dim()}, "recon G");
  check_shape(x_prev, {B, -1, options.d_clip()}, "recon x_prev");
  if (memory_mask.defined()) check_shape(memory_mask, {B, G.size(1)}, "recon memory mask");
  // One cross-attention layer from the previous frame to the memory, then the FFN, both residual.
  at::Tensor h = in_proj(x_prev);
  h = h + attn(norm_query(h), norm_memory(G), memory_mask);
  h = h + ff(h);
  return out_proj(norm_out(h));
}

}  // namespace mvam::memory
