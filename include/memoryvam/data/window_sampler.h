#pragma once
// Training windows over recorded episodes: which frames a Stage 1 / Stage 2 sample looks at.
//
//   mvam::data::WindowSampler sampler(episode_lengths, mvam::data::WindowOptions().context(4).horizon(4).stride(2));
//   auto windows = sampler.sample(step, /*batch=*/8);      // deterministic in (seed, step): resumable
//   // history rows: embeddings[w.episode].narrow(0, 0, w.history_length) → memory::pad_histories(...)
//
// A window at current frame t of an episode of length T:
//   context  r frames  t-(r-1)s, ..., t-s, t      (indices below 0 repeat frame 0: the episode start is padded)
//   future   H_v frames t+s, t+2s, ..., t+H_v·s  (indices past T-1 repeat the last frame, future_valid = false)
//   history  the frames 0..t seen so far, the current one included (the policy runtime appends x_t to the
//            memory before it reads G, so training matches inference); the memory area caps it at t_max
//   complete t >= T - w_eos (the last w_eos frames are the Cue Gate's positive, "task complete" labels)
#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>
#include <torch/arg.h>

namespace mvam::data {

struct WindowOptions {
  /// r: context frames ending at (and including) the current frame.
  TORCH_ARG(int64_t, context) = 4;
  /// H_v: future frames predicted.
  TORCH_ARG(int64_t, horizon) = 4;
  /// Frames between consecutive context / future frames.
  TORCH_ARG(int64_t, stride) = 1;
  /// w_eos: final frames of each episode labelled complete.
  TORCH_ARG(int64_t, w_eos) = 10;
  /// Base seed of the per-step draws.
  TORCH_ARG(uint64_t, seed) = 0;
  /// Largest history slowdown drawn per window (history.time_stretch_max); 1 = none drawn.
  TORCH_ARG(double, history_stretch_max) = 1.0;
 public:  // TORCH_ARG leaves the access private
  /// Throws mvam::Error unless context, horizon, stride >= 1, w_eos >= 0 and history_stretch_max >= 1.
  void validate() const;
};

/// One training sample's frame indices (all within its episode).
struct Window {
  int64_t episode = 0;
  /// Current frame t (the last context frame).
  int64_t t = 0;
  /// [r] context frame indices, oldest first.
  std::vector<int64_t> context;
  /// [H_v] future frame indices.
  std::vector<int64_t> future;
  /// [H_v] false where the future index ran past the episode end and repeats the last frame.
  std::vector<bool> future_valid;
  /// Frames 0..history_length-1 form the history (= t + 1).
  int64_t history_length = 0;
  /// Frames in the episode T.
  int64_t episode_length = 0;
  /// Cue Gate label: t lies in the last w_eos frames.
  bool complete = false;
  /// Slowdown the history is replayed at (memory::stretch_history); 1 = as recorded.
  double history_stretch = 1.0;
};

/// The window at frame t of an episode with `length` frames. Throws mvam::Error when t is outside [0, length).
Window make_window(int64_t episode, int64_t length, int64_t t, const WindowOptions& options);

/// Draws windows uniformly over every frame of every episode (long episodes give proportionally more).
/// The draw for a step depends only on (seed, step), so a resumed run sees the same batches.
class WindowSampler {
 public:
  WindowSampler(std::vector<int64_t> episode_lengths, WindowOptions options);
  std::vector<Window> sample(int64_t step, int64_t batch) const;
  /// Every window of one episode, t = 0..T-1 (evaluation, embedding checks).
  std::vector<Window> episode_windows(int64_t episode) const;
  int64_t num_frames() const { return total_; }
  const WindowOptions& options() const { return options_; }
  const std::vector<int64_t>& lengths() const { return lengths_; }

 private:
  std::vector<int64_t> lengths_, offsets_;
  int64_t total_ = 0;
  WindowOptions options_;
};

}  // namespace mvam::data
