#include "memoryvam/memory/history_cache.h"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::memory {

namespace {

// [D] or [P, D] → [P, D]; checks D.
at::Tensor as_frame(const at::Tensor& x, int64_t d_clip, int64_t tokens) {
  if (x.dim() == 1) {
    check_shape(x, {d_clip}, "history frame x");
    return x.unsqueeze(0);
  }
  check_shape(x, {tokens, d_clip}, "history frame x");
  return x;
}

}  // namespace

std::vector<int64_t> select_frames(int64_t n, int64_t cap, OverflowPolicy policy) {
  if (cap < 2) throw Error("select_frames: cap must be at least 2, got " + std::to_string(cap));
  std::vector<int64_t> keep;
  if (n <= cap) {
    for (int64_t i = 0; i < n; ++i) keep.push_back(i);
    return keep;
  }
  if (policy == OverflowPolicy::kKeepFirstRecent) {
    // The first frame, then the cap−1 most recent.
    keep.push_back(0);
    for (int64_t i = n - cap + 1; i < n; ++i) keep.push_back(i);
    return keep;
  }
  // Uniform: round(i·(n−1)/(cap−1)); distinct because the spacing exceeds one frame.
  for (int64_t i = 0; i < cap; ++i) keep.push_back((2 * i * (n - 1) + (cap - 1)) / (2 * (cap - 1)));
  return keep;
}

at::Tensor stretch_history(const at::Tensor& history, double factor) {
  if (!(factor >= 1.0)) throw Error("stretch_history: factor must be >= 1, got " + std::to_string(factor));
  const int64_t L = history.size(0);
  if (L == 0) throw Error("stretch_history: empty history");
  const int64_t stretched = std::max<int64_t>(L, std::llround(static_cast<double>(L) * factor));
  if (stretched == L) return history;
  // Integer arithmetic: row i shows frame floor(i·L / L'), which ends exactly at frame L − 1.
  const at::Tensor idx = at::div(at::arange(stretched, at::kLong) * L, stretched, "floor");
  return history.index_select(0, idx);
}

HistoryBatch pad_histories(const std::vector<at::Tensor>& histories, int64_t length, OverflowPolicy policy) {
  if (histories.empty()) throw Error("pad_histories: no histories given");
  if (length < 2) throw Error("pad_histories: length must be at least 2, got " + std::to_string(length));
  // Shapes: every history [T_b, P, D] after normalisation.
  std::vector<at::Tensor> h;
  for (size_t b = 0; b < histories.size(); ++b) {
    const at::Tensor& x = histories[b];
    if (x.dim() == 2) h.push_back(x.unsqueeze(1));
    else if (x.dim() == 3) h.push_back(x);
    else throw Error("pad_histories: history " + std::to_string(b) + " must be [T, D] or [T, P, D], got " +
                     shape_string(x.sizes()));
  }
  const int64_t P = h[0].size(1), D = h[0].size(2), B = static_cast<int64_t>(h.size());
  for (size_t b = 0; b < h.size(); ++b) check_shape(h[b], {-1, P, D}, "history " + std::to_string(b));

  HistoryBatch out;
  out.embeddings = torch::zeros({B, length, P, D}, h[0].options());
  out.mask = torch::zeros({B, length}, torch::TensorOptions().dtype(torch::kBool).device(h[0].device()));
  out.frame_index = torch::zeros({B, length}, torch::TensorOptions().dtype(torch::kLong).device(h[0].device()));
  // Fill each row with its kept frames, valid entries first.
  for (int64_t b = 0; b < B; ++b) {
    const auto keep = select_frames(h[b].size(0), length, policy);
    if (keep.empty()) continue;
    const int64_t n = static_cast<int64_t>(keep.size());
    const at::Tensor idx = torch::tensor(keep, torch::TensorOptions().dtype(torch::kLong)).to(h[b].device());
    out.embeddings[b].narrow(0, 0, n).copy_(h[b].index_select(0, idx));
    out.mask[b].narrow(0, 0, n).fill_(true);
    out.frame_index[b].narrow(0, 0, n).copy_(idx);
  }
  return out;
}

HistoryBatch add_embedding_noise(const HistoryBatch& batch, double sigma, c10::optional<at::Generator> generator) {
  if (sigma < 0) throw Error("add_embedding_noise: sigma must be >= 0");
  if (sigma == 0) return batch;
  return add_embedding_noise(batch, at::full({batch.embeddings.size(-1)}, sigma, batch.embeddings.options()),
                             generator);
}

HistoryBatch add_embedding_noise(const HistoryBatch& batch, const at::Tensor& sigma,
                                 c10::optional<at::Generator> generator) {
  check_shape(sigma, {batch.embeddings.size(-1)}, "add_embedding_noise sigma");
  if (!(sigma >= 0).all().item<bool>()) throw Error("add_embedding_noise: every sigma must be >= 0");
  HistoryBatch out = batch;
  const at::Tensor noise = core::shard_randn(batch.embeddings.sizes(), generator, batch.embeddings.options());
  // Only real frames get noise; padding stays exactly zero.
  const at::Tensor m = batch.mask.view({batch.mask.size(0), batch.mask.size(1), 1, 1}).to(noise.dtype());
  out.embeddings = batch.embeddings + noise * sigma.to(noise.options()) * m;
  return out;
}

HistoryBatch training_history(const std::vector<at::Tensor>& histories, const HistoryOptions& options, bool training,
                              c10::optional<at::Generator> generator) {
  options.validate();
  HistoryBatch batch = pad_histories(histories, options.t_max(), options.overflow());
  // Embedding noise is a training-time augmentation only.
  return training ? add_embedding_noise(batch, options.sigma_clip(), generator) : batch;
}

HistoryBatch shuffle_history(const HistoryBatch& batch, c10::optional<at::Generator> generator) {
  HistoryBatch out = batch;
  out.embeddings = batch.embeddings.clone();
  const at::Tensor mask_cpu = batch.mask.to(torch::kCPU);
  // Per row: a random permutation of the valid slots' contents.
  for (int64_t b = 0; b < batch.batch_size(); ++b) {
    const at::Tensor valid = mask_cpu[b].nonzero().view({-1});
    const int64_t n = valid.size(0);
    if (n < 2) continue;
    const at::Tensor perm = at::randperm(n, generator, torch::TensorOptions().dtype(torch::kLong));
    const at::Tensor src = valid.index_select(0, perm).to(batch.embeddings.device());
    const at::Tensor dst = valid.to(batch.embeddings.device());
    out.embeddings[b].index_copy_(0, dst, batch.embeddings[b].index_select(0, src));
  }
  return out;
}

HistoryCache::HistoryCache(const HistoryOptions& options) : options_(options) { options_.validate(); }

void HistoryCache::clear() {
  all_.clear();
  frames_.clear();
  frame_indices_.clear();
  frames_seen_ = 0;
}

void HistoryCache::push(const at::Tensor& x) {
  const at::Tensor f = as_frame(x, options_.d_clip(), options_.tokens_per_frame()).detach();
  const int64_t t = frames_seen_++;
  if (options_.overflow() == OverflowPolicy::kUniform) {
    // Uniform re-selects from the whole episode every time the cap is exceeded.
    all_.push_back(f);
    const auto keep = select_frames(static_cast<int64_t>(all_.size()), options_.t_hist(), options_.overflow());
    frames_.clear();
    frame_indices_.clear();
    for (int64_t i : keep) {
      frames_.push_back(all_[i]);
      frame_indices_.push_back(i);
    }
    return;
  }
  // Keep first + recent: drop the oldest frame after the first once the cap is reached.
  if (size() == options_.t_hist()) {
    frames_.erase(frames_.begin() + 1);
    frame_indices_.erase(frame_indices_.begin() + 1);
  }
  frames_.push_back(f);
  frame_indices_.push_back(t);
}

HistoryBatch HistoryCache::batch() const { return padded_batch({this}); }

HistoryBatch HistoryCache::padded_batch(const std::vector<const HistoryCache*>& caches, int64_t length) {
  if (caches.empty()) throw Error("HistoryCache::padded_batch: no caches given");
  int64_t longest = 0;
  for (const auto* c : caches) longest = std::max(longest, c->size());
  if (length <= 0) length = std::max<int64_t>(longest, 1);
  if (length < longest)
    throw Error("HistoryCache::padded_batch: length " + std::to_string(length) + " is shorter than a cache (" +
                std::to_string(longest) + " frames)");
  const auto& o = caches[0]->options();
  const int64_t B = static_cast<int64_t>(caches.size()), P = o.tokens_per_frame(), D = o.d_clip();
  at::TensorOptions fo = torch::TensorOptions().dtype(torch::kFloat);
  for (const auto* c : caches)
    if (!c->frames().empty()) {
      fo = c->frames()[0].options();
      break;
    }
  HistoryBatch out;
  out.embeddings = torch::zeros({B, length, P, D}, fo);
  out.mask = torch::zeros({B, length}, fo.dtype(torch::kBool));
  out.frame_index = torch::zeros({B, length}, fo.dtype(torch::kLong));
  // Each cache's frames in order, then padding.
  for (int64_t b = 0; b < B; ++b) {
    const auto* c = caches[b];
    const int64_t n = c->size();
    if (n == 0) continue;
    out.embeddings[b].narrow(0, 0, n).copy_(torch::stack(c->frames(), 0));
    out.mask[b].narrow(0, 0, n).fill_(true);
    out.frame_index[b].narrow(0, 0, n).copy_(torch::tensor(c->frame_indices(), fo.dtype(torch::kLong).device(torch::kCPU)));
  }
  return out;
}

}  // namespace mvam::memory
