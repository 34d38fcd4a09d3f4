#pragma once
// The episodic history: frame embeddings x_i ∈ R^{D_clip} of one episode, and padded batches of histories.
//
//   mvam::memory::HistoryCache cache(mc.history);
//   cache.push(x_t);                                    // x_t [D_clip] or [P, D_clip], once per control step
//   auto batch = mvam::memory::HistoryCache::padded_batch({&cache_a, &cache_b});
//   auto G = recap(batch).tokens;                       // [B, K, d]
//
// Overflow (inference, cap t_hist): with the default policy kKeepFirstRecent the cache keeps the episode's first
// frame and the t_hist−1 most recent ones. Why: the first frame shows the initial layout (in LIBERO-Mem every
// object starts on its target plate, which is exactly what the policy must remember), the recent frames show
// progress through the subgoals, and the policy only drops one frame per step, so streaming keys/values stay
// valid (StreamingRecap overwrites one slot). kUniform keeps t_hist frames spread over the whole episode; it
// suits offline analysis but changes which frames are kept at every step, so it cannot be streamed.
//
// Every frame keeps its absolute frame index within the episode (used by the temporal positional encoding),
// whichever frames are kept.
#include <cstdint>
#include <vector>

#include <ATen/core/Tensor.h>
#include <ATen/core/Generator.h>

#include "memoryvam/memory/memory_config.h"

namespace mvam::memory {

/// A right-padded batch of histories. Valid entries come first in each row, in frame order.
struct HistoryBatch {
  /// embeddings [B, T, P, D_clip] float (padded entries are zero).
  at::Tensor embeddings;
  /// mask [B, T] bool, true = a real frame.
  at::Tensor mask;
  /// frame_index [B, T] int64: the frame's index within its episode (0 for padding).
  at::Tensor frame_index;

  int64_t batch_size() const { return embeddings.size(0); }
  int64_t length() const { return embeddings.size(1); }
};

/// Indices (ascending, within 0..n−1) of the frames kept when n frames exceed `cap` (all of them when n ≤ cap).
std::vector<int64_t> select_frames(int64_t n, int64_t cap, OverflowPolicy policy);

/// The history [L, ...] as a run `factor` times slower would have recorded it: round(L·factor) rows (at least L),
/// row i = frame ⌊i·L / L'⌋, so every frame repeats about `factor` times and the last row is the current frame.
/// Throws mvam::Error when factor < 1 or the history is empty.
at::Tensor stretch_history(const at::Tensor& history, double factor);

/// Pads / truncates episode histories to exactly `length` slots (training: length = t_max).
/// histories[b] is [T_b, D_clip] or [T_b, P, D_clip] (T_b may be 0); frames are chosen by select_frames(T_b,
/// length, policy) and keep their original index as frame_index. All histories must share P and D_clip.
HistoryBatch pad_histories(const std::vector<at::Tensor>& histories, int64_t length, OverflowPolicy policy);

/// Training-time augmentation: returns a copy with N(0, sigma²) noise added to the valid entries only
/// (padded entries stay zero). sigma = 0 returns the batch unchanged.
HistoryBatch add_embedding_noise(const HistoryBatch& batch, double sigma,
                                 c10::optional<at::Generator> generator = c10::nullopt);
/// The same with a per-dimension std: sigma [D_clip], every entry ≥ 0.
HistoryBatch add_embedding_noise(const HistoryBatch& batch, const at::Tensor& sigma,
                                 c10::optional<at::Generator> generator = c10::nullopt);

/// The training path in one call: pad_histories(histories, options.t_max(), options.overflow()), then, only when
/// `training` is true, add_embedding_noise(..., options.sigma_clip()).
HistoryBatch training_history(const std::vector<at::Tensor>& histories, const HistoryOptions& options, bool training,
                              c10::optional<at::Generator> generator = c10::nullopt);

/// Shuffled-memory control: permutes the valid entries of each row (the embeddings move; each slot keeps its
/// frame_index and mask), so content and temporal position are decoupled.
HistoryBatch shuffle_history(const HistoryBatch& batch, c10::optional<at::Generator> generator = c10::nullopt);

/// One episode's history at inference time.
class HistoryCache {
 public:
  explicit HistoryCache(const HistoryOptions& options);

  /// Appends the embedding of the current frame: x [D_clip] or [P, D_clip]. Its frame index is the number of
  /// frames pushed before it. Past t_hist frames the overflow policy decides what is kept.
  void push(const at::Tensor& x);
  /// Starts a new episode.
  void clear();

  /// Frames currently held (≤ t_hist).
  int64_t size() const { return static_cast<int64_t>(frames_.size()); }
  /// Frames pushed since the last clear().
  int64_t frames_seen() const { return frames_seen_; }
  /// The held frames, each [P, D_clip], and their frame indices, in frame order.
  const std::vector<at::Tensor>& frames() const { return frames_; }
  const std::vector<int64_t>& frame_indices() const { return frame_indices_; }

  /// This episode as a batch of one, size() long (one padded slot when empty): embeddings [1, size(), P, D_clip].
  HistoryBatch batch() const;
  /// Several episodes, padded to the longest (or to `length` when > 0).
  static HistoryBatch padded_batch(const std::vector<const HistoryCache*>& caches, int64_t length = 0);

  const HistoryOptions& options() const { return options_; }

 private:
  HistoryOptions options_;
  // For kUniform every pushed frame is kept in all_ and the held set re-selected from it.
  std::vector<at::Tensor> all_;
  std::vector<at::Tensor> frames_;
  std::vector<int64_t> frame_indices_;
  int64_t frames_seen_ = 0;
};

}  // namespace mvam::memory
