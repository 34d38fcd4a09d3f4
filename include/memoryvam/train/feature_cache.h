#pragma once
// Stage 2's frozen work done once: the backbone features of every training window, for the variants whose
// backbone does not read the memory (none, pathway2). Their backbone is frozen and its input (context latents,
// instruction, per-window noise) is fixed, so recomputing the features every step repeats the same forward pass;
// it was 63 % of a Stage 2 step (docs/results.md).
//
//   auto cache = mvam::train::FeatureCache::build(model, data, sampler, text, seed, {});
//   mvam::backbone::BackboneFeatures f = cache->gather(windows);   // = window_features(...) recomputed
//
// Window (e, t) is computed from the noise window_feature_noise draws for it, which is also what the uncached
// path draws, so a window's features do not depend on the batch or step it is drawn in. Only the tensors the
// decoder and gate read are kept: frame tokens (UNet's Video Former) or the layer tokens the DiT's action
// transformer reads (the others stay undefined), and the pooled features when the model has a Cue Gate.
#include <cstdint>
#include <optional>
#include <vector>

#include <ATen/core/Tensor.h>

#include "memoryvam/backbone/text_encoder.h"
#include "memoryvam/backbone/video_backbone.h"
#include "memoryvam/data/window_sampler.h"
#include "memoryvam/policy/policy_model.h"
#include "memoryvam/train/training_data.h"

namespace mvam::train {

/// Noise ε [B, H_v, C, h, w] for the windows' feature passes: row b from a generator seeded by (seed, episode, t).
at::Tensor window_feature_noise(const backbone::VideoBackbone& backbone, const std::vector<data::Window>& windows,
                                uint64_t seed);

/// The frozen backbone's features of `windows` (eval mode, no gradient), conditioned on each episode's instruction
/// (text: the encodings of data.instructions()) and with window_feature_noise. Throws mvam::Error when the model's
/// backbone reads the memory (Pathway 1): its features then depend on trained weights.
backbone::BackboneFeatures window_features(policy::PolicyModelImpl& model, const TrainingData& data,
                                           const std::vector<data::Window>& windows,
                                           const backbone::TextEncoding& text, uint64_t seed);

/// Whether caching pays: a window costs about the same to compute for the cache as inside a step (UNet 9 vs 10.6 ms,
/// DiT 4.9 vs 3.5 ms, bench/README.md), so the cache of all `windows` saves time once a run draws more than that
/// many: `draws` (steps x batch) >= min_draws x windows. min_draws = 0: always.
bool feature_cache_pays(int64_t draws, int64_t windows, double min_draws);

struct FeatureCacheOptions {
  /// Windows per backbone forward while building.
  int64_t batch = 32;
  /// Largest cache kept in memory; above it build() returns nothing and Stage 2 recomputes (stage2.feature_cache_gb).
  double max_gb = 8.0;
};

class FeatureCache {
 public:
  /// Computes window_features for every window the sampler can draw (every frame of every episode), in episode
  /// order, `options.batch` windows per pass, with a progress line. Returns nullopt (and logs why) when the cache
  /// would exceed options.max_gb.
  static std::optional<FeatureCache> build(policy::PolicyModelImpl& model, const TrainingData& data,
                                           const data::WindowSampler& sampler, const backbone::TextEncoding& text,
                                           uint64_t seed, const FeatureCacheOptions& options);

  /// The cached features of `windows` (rows in window order); fields the cache does not keep stay undefined.
  backbone::BackboneFeatures gather(const std::vector<data::Window>& windows) const;

  int64_t num_windows() const { return offsets_.empty() ? 0 : offsets_.back(); }
  double gigabytes() const;

 private:
  std::vector<int64_t> offsets_;  ///< [E + 1]: row of episode e's frame 0
  at::Tensor frame_tokens_;       ///< [N, F, N_tok, D_vis] or undefined
  at::Tensor pooled_;             ///< [N, D_pool] or undefined
  std::vector<at::Tensor> layer_tokens_;  ///< per backbone layer [N, N_l, D_l], undefined where unread (DiT)
};

}  // namespace mvam::train
