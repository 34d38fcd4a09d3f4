#include "memoryvam/data/window_sampler.h"

#include <algorithm>

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"

namespace mvam::data {

void WindowOptions::validate() const {
  if (context() < 1 || horizon() < 1 || stride() < 1)
    throw Error("WindowOptions: context, horizon and stride must be >= 1");
  if (w_eos() < 0) throw Error("WindowOptions: w_eos must be >= 0");
  if (!(history_stretch_max() >= 1.0)) throw Error("WindowOptions: history_stretch_max must be >= 1");
}

Window make_window(int64_t episode, int64_t length, int64_t t, const WindowOptions& o) {
  if (length < 1) throw Error("make_window: episode " + std::to_string(episode) + " has no frames");
  if (t < 0 || t >= length)
    throw Error("make_window: frame " + std::to_string(t) + " is outside episode " + std::to_string(episode) +
                " of length " + std::to_string(length));
  Window w;
  w.episode = episode;
  w.t = t;
  // Context: r frames ending at t, padded at the episode start by repeating frame 0.
  for (int64_t i = o.context() - 1; i >= 0; --i) w.context.push_back(std::max<int64_t>(0, t - i * o.stride()));
  // Future: H_v frames after t, padded at the episode end by repeating the last frame.
  for (int64_t k = 1; k <= o.horizon(); ++k) {
    const int64_t f = t + k * o.stride();
    w.future.push_back(std::min(f, length - 1));
    w.future_valid.push_back(f <= length - 1);
  }
  w.history_length = t + 1;
  w.episode_length = length;
  w.complete = t >= length - o.w_eos();
  return w;
}

WindowSampler::WindowSampler(std::vector<int64_t> episode_lengths, WindowOptions options)
    : lengths_(std::move(episode_lengths)), options_(std::move(options)) {
  options_.validate();
  if (lengths_.empty()) throw Error("WindowSampler: no episodes; is the dataset empty?");
  for (size_t e = 0; e < lengths_.size(); ++e) {
    if (lengths_[e] < 1) throw Error("WindowSampler: episode " + std::to_string(e) + " has no frames");
    offsets_.push_back(total_);
    total_ += lengths_[e];
  }
}

std::vector<Window> WindowSampler::sample(int64_t step, int64_t batch) const {
  // A generator of its own, seeded by (seed, step): the global RNG is left alone and resume is exact.
  auto gen = at::detail::createCPUGenerator(core::derive_seed(options_.seed(), "window/" + std::to_string(step)));
  at::Tensor flat = at::randint(total_, {batch}, gen, at::TensorOptions().dtype(at::kLong));
  auto acc = flat.accessor<int64_t, 1>();
  std::vector<Window> out;
  out.reserve(static_cast<size_t>(batch));
  for (int64_t b = 0; b < batch; ++b) {
    const int64_t f = acc[b];
    const auto it = std::upper_bound(offsets_.begin(), offsets_.end(), f) - 1;
    const int64_t e = it - offsets_.begin();
    out.push_back(make_window(e, lengths_[static_cast<size_t>(e)], f - *it, options_));
  }
  // Drawn after the frames, and only when enabled, so the windows themselves do not depend on it.
  if (options_.history_stretch_max() > 1.0) {
    const at::Tensor u = at::rand({batch}, gen, at::kDouble);
    const auto ua = u.accessor<double, 1>();
    for (int64_t b = 0; b < batch; ++b) out[b].history_stretch = 1.0 + (options_.history_stretch_max() - 1.0) * ua[b];
  }
  return out;
}

std::vector<Window> WindowSampler::episode_windows(int64_t episode) const {
  if (episode < 0 || episode >= static_cast<int64_t>(lengths_.size()))
    throw Error("WindowSampler: episode " + std::to_string(episode) + " out of range");
  std::vector<Window> out;
  for (int64_t t = 0; t < lengths_[static_cast<size_t>(episode)]; ++t)
    out.push_back(make_window(episode, lengths_[static_cast<size_t>(episode)], t, options_));
  return out;
}

}  // namespace mvam::data
