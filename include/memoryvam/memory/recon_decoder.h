#pragma once
// Delta-reconstruction decoder (paper Sec. 3.4): from the memory tokens G and the previous frame embedding
// x_{j−1} it predicts Δx_j = x_j − x_{j−1}, forcing G to hold what changed during the episode.
//
//   h  = in_proj(x_{j−1})                                   [B, M−1, d]
//   h  = h + attn(norm_query(h), norm_memory(G))            one cross-attention layer (bias-free q/k/v/out)
//   h  = h + fc2(GELU(fc1(LayerNorm(h))))
//   Δ̂ = out_proj(norm_out(h))                              [B, M−1, D_clip]
//
// Weight names: in_proj.{weight [d, D_clip], bias [d]}, norm_query.{weight,bias} [d], norm_memory.{weight,bias}
// [d], attn.to_q/to_k/to_v.weight [H·dh, d], attn.to_out.weight [d, H·dh], ff.norm.{weight,bias} [d],
// ff.fc1.{weight [m·d, d], bias}, ff.fc2.{weight [d, m·d], bias}, norm_out.{weight,bias} [d],
// out_proj.{weight [D_clip, d], bias [D_clip]}.
#include <cstdint>

#include <torch/nn/cloneable.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/memory/memory_config.h"
#include "memoryvam/memory/recap_compressor.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/feed_forward.h"

namespace mvam::memory {

/// Inputs and targets of the reconstruction loss for a history batch.
struct ReconTargets {
  /// x_prev [B, M−1, D_clip] = x_0 .. x_{M−2}
  at::Tensor x_prev;
  /// delta [B, M−1, D_clip] = x_j − x_{j−1}
  at::Tensor delta;
  /// mask [B, M−1] bool: both frames of the pair are valid.
  at::Tensor mask;
};

/// Builds the pairs from x [B, M, D_clip] (or [B, M, P, D_clip], averaged over P) and mask [B, M] bool.
/// With frame_index [B, M] (the history's frame numbers), a row of consecutive frames drops the pair that jumps:
/// the truncation gap between frame 0 and the recent frames of keep_first_recent. Requires M ≥ 2.
ReconTargets recon_targets(const at::Tensor& x, const at::Tensor& mask, const at::Tensor& frame_index = {});

/// L_recon as the paper normalises it: per sample, 1/(M_b − 1) times the sum over its valid pairs of ||Δ̂ − Δ||²
/// (squared L2 norm over D_clip), then the mean over the samples with at least one valid pair. pred/delta
/// [B, M−1, D_clip], mask [B, M−1] bool. With no valid pair at all the loss is 0, still attached to `pred`.
at::Tensor recon_loss(const at::Tensor& pred, const at::Tensor& delta, const at::Tensor& mask);

class ReconDecoderImpl : public torch::nn::Cloneable<ReconDecoderImpl> {
 public:
  explicit ReconDecoderImpl(const ReconOptions& options);
  void reset() override;

  /// G [B, K, d]; x_prev [B, M−1, D_clip]; memory_mask [B, K] bool or undefined. Returns Δ̂ [B, M−1, D_clip].
  at::Tensor forward(const at::Tensor& G, const at::Tensor& x_prev, const at::Tensor& memory_mask = {});

  ReconOptions options;
  torch::nn::Linear in_proj{nullptr}, out_proj{nullptr};
  torch::nn::LayerNorm norm_query{nullptr}, norm_memory{nullptr}, norm_out{nullptr};
  nn::Attention attn{nullptr};
  nn::FeedForward ff{nullptr};
};
TORCH_MODULE(ReconDecoder);

/// The look-ahead loss (ReconOptions::ahead, not in the paper): recon_loss of decoder(G, x_t) against
/// x_{t+K} − x_t, one pair per row. from = x_t, to = x_{t+K}: standardised frames [B, D_clip] or [B, P, D_clip]
/// (through their mean token, as recon_targets does).
at::Tensor ahead_loss(ReconDecoderImpl& decoder, const RecapOutput& G, const at::Tensor& from, const at::Tensor& to);

}  // namespace mvam::memory
