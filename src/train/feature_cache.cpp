#include "memoryvam/train/feature_cache.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/core/seed.h"

namespace mvam::train {

at::Tensor window_feature_noise(const backbone::VideoBackbone& backbone, const std::vector<data::Window>& windows,
                                uint64_t seed) {
  std::vector<at::Tensor> rows;
  rows.reserve(windows.size());
  for (const auto& w : windows)
    rows.push_back(backbone.feature_noise(1, core::derive_seed(seed, fmt::format("stage2/features/{}/{}", w.episode, w.t))));
  return torch::cat(rows, 0);
}

backbone::BackboneFeatures window_features(policy::PolicyModelImpl& model, const TrainingData& data,
                                           const std::vector<data::Window>& windows,
                                           const backbone::TextEncoding& text, uint64_t seed) {
  if (model.memory_config.in_backbone())
    throw Error("window_features: the backbone reads the memory (Pathway 1), so its features are not frozen");
  // Context latents [B, r, C, h, w] and the episodes' instructions.
  std::vector<at::Tensor> ctx;
  std::vector<int64_t> ids;
  for (const auto& w : windows) {
    const TrainingEpisode& e = data.episodes().at(static_cast<size_t>(w.episode));
    ctx.push_back(e.latents.index_select(0, at::tensor(w.context, at::kLong)));
    ids.push_back(e.instruction_id);
  }
  const c10::Device device = text.tokens.device();  // the model's (the task moved the encodings there)
  const backbone::TextEncoding t = text.index_select(at::tensor(ids, at::kLong).to(device));
  torch::NoGradGuard no_grad;
  model.backbone->module()->eval();
  return model.backbone->features_from_noise(torch::stack(ctx).to(device), {t.tokens, t.mask, {}, {}},
                                             window_feature_noise(*model.backbone, windows, seed).to(device));
}

bool feature_cache_pays(int64_t draws, int64_t windows, double min_draws) {
  return static_cast<double>(draws) >= min_draws * static_cast<double>(windows);
}

std::optional<FeatureCache> FeatureCache::build(policy::PolicyModelImpl& model, const TrainingData& data,
                                                const data::WindowSampler& sampler,
                                                const backbone::TextEncoding& text, uint64_t seed,
                                                const FeatureCacheOptions& options) {
  if (options.batch < 1) throw Error("FeatureCache: batch must be >= 1");
  // What the decoder and gate read, and its size.
  const backbone::FeatureDims d = model.backbone->feature_dims();
  const bool keep_frames = static_cast<bool>(model.action_head), keep_layers = !keep_frames;
  const bool keep_pooled = static_cast<bool>(model.cue_gate);
  // The action transformer's layer n reads backbone layer ⌊n·L_b / L⌋; the other layers are not kept.
  const int64_t Lb = static_cast<int64_t>(d.layer_dims.size());
  std::vector<bool> keep_layer(static_cast<size_t>(Lb), false);
  if (keep_layers)
    for (int64_t n = 0, L = model.action_transformer->options.num_layers(); n < L; ++n)
      keep_layer[static_cast<size_t>(n * Lb / L)] = true;
  int64_t floats = keep_pooled ? d.pooled_dim : 0;
  if (keep_frames) floats += d.num_frames * d.tokens_per_frame * d.token_dim;
  for (int64_t l = 0; l < Lb; ++l)
    if (keep_layer[static_cast<size_t>(l)]) floats += d.layer_num_tokens[l] * d.layer_dims[l];
  const int64_t n = sampler.num_frames();
  const double gb = 4.0 * static_cast<double>(floats) * static_cast<double>(n) / 1e9;
  if (gb > options.max_gb) {
    spdlog::warn("stage2: the feature cache would take {:.2f} GB (> stage2.feature_cache_gb = {:.2f}); recomputing "
                 "the frozen backbone every step instead", gb, options.max_gb);
    return std::nullopt;
  }

  FeatureCache c;
  c.offsets_.push_back(0);
  std::vector<data::Window> all;
  for (size_t e = 0; e < sampler.lengths().size(); ++e) {
    const auto w = sampler.episode_windows(static_cast<int64_t>(e));
    all.insert(all.end(), w.begin(), w.end());
    c.offsets_.push_back(c.offsets_.back() + static_cast<int64_t>(w.size()));
  }
  std::vector<at::Tensor> frames, pooled;
  std::vector<std::vector<at::Tensor>> layers;
  core::Progress bar(fmt::format("stage2 feature cache ({:.2f} GB)", gb), n, "win");
  for (int64_t i = 0; i < n; i += options.batch) {
    const std::vector<data::Window> part(all.begin() + i, all.begin() + std::min(n, i + options.batch));
    backbone::BackboneFeatures f = window_features(model, data, part, text, seed);
    if (keep_frames) frames.push_back(f.frame_tokens.contiguous());
    if (keep_pooled) pooled.push_back(f.pooled.contiguous());
    if (keep_layers) {
      for (int64_t l = 0; l < Lb; ++l)
        if (!keep_layer[static_cast<size_t>(l)]) f.layer_tokens[static_cast<size_t>(l)] = at::Tensor();
      layers.push_back(f.layer_tokens);
    }
    bar.update(static_cast<int64_t>(part.size()));
  }
  bar.finish();
  if (keep_frames) c.frame_tokens_ = torch::cat(frames, 0);
  if (keep_pooled) c.pooled_ = torch::cat(pooled, 0);
  if (keep_layers) {
    for (int64_t l = 0; l < Lb; ++l) {
      std::vector<at::Tensor> parts;
      if (keep_layer[static_cast<size_t>(l)])
        for (const auto& b : layers) parts.push_back(b[static_cast<size_t>(l)]);
      c.layer_tokens_.push_back(parts.empty() ? at::Tensor() : torch::cat(parts, 0));
    }
  }
  return c;
}

backbone::BackboneFeatures FeatureCache::gather(const std::vector<data::Window>& windows) const {
  std::vector<int64_t> rows;
  rows.reserve(windows.size());
  for (const auto& w : windows) {
    if (w.episode < 0 || w.episode + 1 >= static_cast<int64_t>(offsets_.size()) ||
        w.t >= offsets_[w.episode + 1] - offsets_[w.episode])
      throw Error(fmt::format("FeatureCache: window (episode {}, t {}) is not in the cache", w.episode, w.t));
    rows.push_back(offsets_[w.episode] + w.t);
  }
  c10::Device device(c10::kCPU);  // where the cached features live (the model's device when they were computed)
  for (const auto& t : layer_tokens_)
    if (t.defined()) device = t.device();
  if (pooled_.defined()) device = pooled_.device();
  if (frame_tokens_.defined()) device = frame_tokens_.device();
  const at::Tensor idx = at::tensor(rows, at::kLong).to(device);
  backbone::BackboneFeatures f;
  if (frame_tokens_.defined()) f.frame_tokens = frame_tokens_.index_select(0, idx);
  if (pooled_.defined()) f.pooled = pooled_.index_select(0, idx);
  for (const auto& l : layer_tokens_) f.layer_tokens.push_back(l.defined() ? l.index_select(0, idx) : at::Tensor());
  return f;
}

double FeatureCache::gigabytes() const {
  double bytes = 0;
  auto add = [&](const at::Tensor& t) { bytes += t.defined() ? static_cast<double>(t.nbytes()) : 0.0; };
  add(frame_tokens_);
  add(pooled_);
  for (const auto& l : layer_tokens_) add(l);
  return bytes / 1e9;
}

}  // namespace mvam::train
