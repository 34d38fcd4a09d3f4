#pragma once
// Recap Compressor (paper Sec. 3.1): a Flamingo-style Perceiver resampler that turns the episodic history into
// K memory tokens G ∈ R^{K×d}.
//
//   x̃      = (x − input_mean) / input_std   (only with recap.standardize_input)      [B, T, P, D_clip]
//   media  = Linear(D_clip → d)(x̃) + temporal_pe(frame_index) + token_pe(p)          [B, T·P, d]
//   G_0    = latents (K learned queries)                                              [B, K, d]
//          + change_out(c)  with recap.change_sum, where (our addition, not in the paper)
//     c    = 0.25 · Σ_{j ≥ 1 valid} mean_p ReLU(change_proj(x̃_j − x̃_{j−1}))                [B, d]
//            (bias-free projections, change_out zero-initialised: a still scene adds nothing, and before
//            training the compressor is the paper's)
//   for each of L blocks:
//     kv   = concat(norm_media(media), norm_latents(G))                               [B, T·P + K, d]
//     G    = G + to_out(attention(to_q(norm_latents(G)), to_k(kv), to_v(kv)))  (bias-free projections,
//                                                                     padded media masked out of the keys)
//     G    = G + fc2(GELU(fc1(LayerNorm(G))))
//   G      = LayerNorm(G)
//
// Weight names (named_parameters(), also the golden reference's safetensors keys):
//   input_proj.weight [d, D_clip], input_proj.bias [d], latents [K, d], token_pe [P, d],
//   temporal_pe [t_hist, d] (only when temporal_pe = "learned"),
//   layers.{l}.norm_media.{weight,bias} [d], layers.{l}.norm_latents.{weight,bias} [d],
//   layers.{l}.attn.to_q.weight [H·dh, d], layers.{l}.attn.to_k.weight [H·dh, d],
//   layers.{l}.attn.to_v.weight [H·dh, d], layers.{l}.attn.to_out.weight [d, H·dh],
//   layers.{l}.ff.norm.{weight,bias} [d], layers.{l}.ff.fc1.{weight [m·d, d], bias [m·d]},
//   layers.{l}.ff.fc2.{weight [d, m·d], bias [d]}, norm.{weight,bias} [d];
//   change_proj.weight [d, D_clip], change_out.weight [d, d] (only with change_sum);
//   buffers input_mean [D_clip], input_std [D_clip] only with standardize_input (set_input_stats; identity until
//   then), so the statistics travel in every checkpoint with the weights.
// (Flamingo's fused to_kv [2·H·dh, d] is to_k stacked on top of to_v.)
//
// Streaming (StreamingRecap): the media keys/values of a history frame depend only on that frame, so they are
// projected once per layer when the frame arrives and cached; each step then costs the new frame's projection
// plus L cross-attentions of K queries over the cache. The change sum is kept per slot and in total: one term per
// appended frame and one per memory() (the step from the first held frame to the oldest recent one).
#include <cstdint>
#include <optional>
#include <vector>

#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/memory/history_cache.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/feed_forward.h"

namespace mvam::memory {

/// The memory tokens handed to both pathways.
struct RecapOutput {
  /// tokens [B, K, d]
  at::Tensor tokens;
  /// mask [B, K] bool: all true for a row with at least one valid history frame, all false otherwise
  /// (consumers must then ignore the row's tokens, e.g. by passing the mask to attention).
  at::Tensor mask;

  /// "No memory": zeros [B, K, d] and an all-false mask, for the no-memory variant or an empty history.
  static RecapOutput none(int64_t batch, int64_t num_queries, int64_t dim, const at::TensorOptions& options = {});
};

/// What a block computes from its latents alone (norm_latents, then to_q and to_k / to_v): q [B, H, K, dh] and the
/// latents' own keys/values [B, H, K, dh]. For the first block these depend on the learned queries only.
struct LatentProjection {
  at::Tensor q;
  nn::KeyValue kv;
};

/// One Perceiver block of the resampler.
class PerceiverBlockImpl : public torch::nn::Cloneable<PerceiverBlockImpl> {
 public:
  explicit PerceiverBlockImpl(const RecapOptions& options);
  void reset() override;

  /// Keys/values of media tokens [B, N, d] → [B, H, N, dh] each (norm_media then to_k / to_v).
  nn::KeyValue media_kv(const at::Tensor& media);
  /// latents [B, K, d] → their query and own keys/values.
  LatentProjection project_latents(const at::Tensor& latents);
  /// latents [B, K, d]; media keys/values [B, H, N, dh]; media_mask [B, N] bool. Returns the updated latents.
  at::Tensor forward(const at::Tensor& latents, const nn::KeyValue& media, const at::Tensor& media_mask);
  /// The same with project_latents(latents) given (computed once where the latents are fixed).
  at::Tensor forward(const at::Tensor& latents, const LatentProjection& own, const nn::KeyValue& media,
                     const at::Tensor& media_mask);

  RecapOptions options;
  torch::nn::LayerNorm norm_media{nullptr}, norm_latents{nullptr};
  nn::Attention attn{nullptr};
  nn::FeedForward ff{nullptr};
};
TORCH_MODULE(PerceiverBlock);

class RecapCompressorImpl : public torch::nn::Cloneable<RecapCompressorImpl> {
 public:
  explicit RecapCompressorImpl(const RecapOptions& options);
  void reset() override;

  /// history.embeddings [B, T, P, D_clip] (or [B, T, D_clip] when P = 1), mask [B, T], frame_index [B, T].
  /// Returns tokens [B, K, d] and mask [B, K]. With options.shuffle_history the valid entries are permuted first.
  RecapOutput forward(const HistoryBatch& history);

  /// Media tokens: standardised embeddings [B, T, P, D_clip] (from standardize()), frame_index [B, T] →
  /// [B, T·P, d] (projection and both encodings). The caller standardises, so the change sum can share the pass.
  at::Tensor embed_media(const at::Tensor& standardized, const at::Tensor& frame_index);
  /// embeddings [..., D_clip] → (x − input_mean) / input_std with standardize_input, else x unchanged.
  at::Tensor standardize(const at::Tensor& embeddings) const;
  /// Sets the standardisation statistics mean, std [D_clip] (std > 0). Throws mvam::Error without
  /// standardize_input, for a wrong width, or for a non-finite or non-positive std.
  void set_input_stats(const at::Tensor& mean, const at::Tensor& std);
  /// Training augmentation in the units the compressor reads: add_embedding_noise with σ·input_std per dimension
  /// under standardize_input (σ on the standardised values), plain σ otherwise.
  HistoryBatch add_noise(const HistoryBatch& history, double sigma) const;
  /// With change_sum: the sum of the changes between consecutive valid frames of each row, c [B, d] (header
  /// formula; history as forward() takes it, after any shuffle). Throws mvam::Error without change_sum.
  at::Tensor change_summary(const HistoryBatch& history);
  /// The same sum on embeddings already masked and standardised, x [B, T, P, D_clip] with valid [B, T] bool
  /// (valid entries first in each row, in frame order).
  at::Tensor change_summary(const at::Tensor& standardized, const at::Tensor& valid);
  /// One frame-to-frame term of that sum, before the 0.25 scale: standardised change [..., P, D_clip] → [..., d].
  at::Tensor change_term(const at::Tensor& standardized_change);
  /// Temporal encoding of frame indices [N] int64 → [N, d].
  at::Tensor temporal_encoding(const at::Tensor& frame_index);
  /// Runs the L blocks on precomputed per-layer media keys/values; media_mask [B, N] bool. Returns G [B, K, d]
  /// (after the final LayerNorm). `first`, when given, is first_projection(batch), which depends on the weights
  /// only, so a caller that runs many steps with unchanged weights computes it once. `change`, the
  /// change_summary [B, d], is required with change_sum (the queries then depend on the history, so `first`
  /// must not be given) and must be undefined without.
  at::Tensor resample(const std::vector<nn::KeyValue>& media_kv, const at::Tensor& media_mask, int64_t batch,
                      const LatentProjection* first = nullptr, const at::Tensor& change = {});
  /// The first block's projection of the learned queries, for B rows.
  LatentProjection first_projection(int64_t batch);

  RecapOptions options;
  torch::nn::Linear input_proj{nullptr};
  at::Tensor latents, token_pe, temporal_pe;
  at::Tensor input_mean, input_std;  ///< [D_clip] buffers (undefined without standardize_input)
  torch::nn::ModuleList layers{nullptr};
  torch::nn::LayerNorm norm{nullptr};
  torch::nn::Linear change_proj{nullptr}, change_out{nullptr};  ///< only with change_sum
};
TORCH_MODULE(RecapCompressor);

/// Incremental inference for B episodes running in lockstep: append(x_t) once per control step, memory() when
/// G is needed. Equals RecapCompressor::forward on the same kept frames to 1e-5. Holds per-layer media
/// keys/values in preallocated buffers of t_hist slots; past t_hist frames (overflow kKeepFirstRecent only)
/// slot 0 keeps the first frame and the oldest other slot is overwritten. Attention ignores key order, so slot
/// order does not matter. With shuffle_history, memory() recomputes from the stored embeddings instead. The change
/// sum is kept per slot and in total, so it costs one term per append and one per memory(), past the cap too.
class StreamingRecap {
 public:
  /// `recap` is shared, not copied (its weights may keep training elsewhere; call reset() after changing them).
  StreamingRecap(RecapCompressor recap, int64_t t_hist, OverflowPolicy overflow = OverflowPolicy::kKeepFirstRecent);

  /// x_t [B, D_clip] or [B, P, D_clip]; its frame index is the number of appends since reset().
  void append(const at::Tensor& x_t);
  /// G of everything appended so far. Before the first append: all-false mask.
  RecapOutput memory();
  /// Forgets every episode (call at episode start).
  void reset();

  int64_t frames_seen() const { return frames_seen_; }
  /// Frames currently held (≤ t_hist).
  int64_t size() const { return filled_; }
  /// The held frames as a batch, in frame order (for checking against RecapCompressor::forward).
  HistoryBatch history() const;

 private:
  RecapCompressor recap_;
  int64_t t_hist_;
  OverflowPolicy overflow_;
  int64_t batch_ = 0, tokens_ = 0, filled_ = 0, frames_seen_ = 0, next_slot_ = 1;
  std::vector<nn::KeyValue> kv_;  // per layer: [B, H, t_hist·P, dh]
  std::optional<LatentProjection> first_;  // the first block's projection of the queries, once per episode
  at::Tensor raw_;                // [B, t_hist, P, D_clip]
  std::vector<int64_t> slot_frame_;  // frame index held by each slot
  // change_sum: the first and the previous frame standardised [B, P, D_clip], each slot's term (its frame's change
  // from the frame before it) [B, t_hist, d] and the sum of the held slots' terms [B, d].
  at::Tensor first_frame_, prev_, tau_, total_;
};

}  // namespace mvam::memory
