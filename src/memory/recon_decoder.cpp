#include "memoryvam/memory/recon_decoder.h"

#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::memory {

ReconTargets recon_targets(const at::Tensor& x_in, const at::Tensor& mask, const at::Tensor& frame_index) {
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
  if (frame_index.defined()) {
    check_shape(frame_index, {B, M}, "recon frame_index");
    // A history of consecutive frames (median step 1) whose pair jumps holds the truncation gap of
    // keep_first_recent (frame 0, then frame n − t_max + 1): Δ across it is not a step of the episode, so it is
    // skipped. Evenly subsampled histories (every step > 1) keep all their pairs.
    const at::Tensor fi = frame_index.to(torch::kCPU, torch::kLong);
    const at::Tensor step = fi.narrow(1, 1, M - 1) - fi.narrow(1, 0, M - 1);  // [B, M−1]
    const at::Tensor pm = t.mask.to(torch::kCPU);
    at::Tensor keep = torch::ones({B, M - 1}, torch::kBool);
    for (int64_t b = 0; b < B; ++b) {
      const at::Tensor valid_steps = step[b].masked_select(pm[b]);
      if (valid_steps.numel() == 0 || valid_steps.median().item<int64_t>() != 1) continue;
      keep[b] = step[b] <= 1;
    }
    t.mask = t.mask.logical_and(keep.to(t.mask.device()));
  }
  return t;
}

at::Tensor ahead_loss(ReconDecoderImpl& decoder, const RecapOutput& G, const at::Tensor& from, const at::Tensor& to) {
  check_shape(to, from.sizes().vec(), "look-ahead frame x_{t+K}");
  // A two-frame history (x_t, x_{t+K}) per row: its one pair is the target.
  const at::Tensor pair = torch::stack({from, to}, 1);  // [B, 2, (P,) D_clip]
  const ReconTargets t = recon_targets(pair, torch::ones({pair.size(0), 2}, pair.options().dtype(torch::kBool)));
  return recon_loss(decoder.forward(G.tokens, t.x_prev, G.mask), t.delta, t.mask);
}

at::Tensor recon_loss(const at::Tensor& pred, const at::Tensor& delta, const at::Tensor& mask) {
  check_dim(pred, 3, "recon prediction");
  check_shape(delta, {pred.size(0), pred.size(1), pred.size(2)}, "recon target delta");
  check_shape(mask, {pred.size(0), pred.size(1)}, "recon pair mask");
  // The paper's normalisation: squared L2 per pair, 1/(M_b − 1) over each sample's valid pairs, then the mean over
  // the samples that have one (a long history does not outweigh a short one).
  const at::Tensor m = mask.to(pred.dtype());
  const at::Tensor per_pair = (pred - delta).pow(2).sum(-1);  // [B, M−1]
  const at::Tensor pairs = m.sum(1);                          // [B]
  const at::Tensor per_sample = (per_pair * m).sum(1) / pairs.clamp_min(1.0);
  const at::Tensor has = (pairs > 0).to(pred.dtype());
  return (per_sample * has).sum() / core::shard_normaliser(has.sum()).clamp_min(1.0);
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
  at::Tensor h = nn::linear(in_proj, x_prev);
  h = h + attn(norm_query(h), norm_memory(G), memory_mask);
  h = h + ff(h);
  return nn::linear(out_proj, norm_out(h));
}

}  // namespace mvam::memory
