#include "memoryvam/memory/recap_bench.h"

#include <algorithm>
#include <chrono>

#include <torch/torch.h>

#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/op_census.h"
#include "memoryvam/memory/recap_compressor.h"

namespace mvam::memory {

namespace {

using Clock = std::chrono::steady_clock;

double median_ms(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int64_t recap_step_flops(const RecapOptions& o, int64_t history_frames, bool streaming) {
  const int64_t P = o.tokens_per_frame(), D = o.d_clip(), d = o.dim(), K = o.num_queries(), L = o.num_layers();
  const int64_t inner = o.num_heads() * o.head_dim(), f = o.ffn_mult() * d;
  const int64_t N = history_frames * P + K;  // keys per cross-attention
  // Per media token: input projection + keys and values in every layer.
  const int64_t per_token = 2 * D * d + L * 2 * d * 2 * inner;
  // Latent path per layer: q, own k/v, scores, weighted sum, out, FFN.
  const int64_t latent = L * (2 * K * d * inner + 2 * K * d * 2 * inner + 2 * 2 * K * N * inner + 2 * K * inner * d +
                              2 * 2 * K * d * f);
  const int64_t tokens = streaming ? P : history_frames * P;
  // The first block's queries come from the learned latents alone: streaming projects them (q, own k/v) once per
  // episode, at its first step. With the change sum they depend on the history, so they are projected every step.
  const bool cached_queries = streaming && history_frames > 1 && !o.change_sum();
  const int64_t cached = cached_queries ? 2 * K * d * inner + 2 * K * d * 2 * inner : 0;
  // The change sum: one term per frame change through change_proj (full: every consecutive pair; streaming: the new
  // frame's and the bridge from the first held frame to the oldest recent one), then change_out.
  int64_t change = 0;
  if (o.change_sum()) {
    const int64_t term = P * 2 * D * d;
    const int64_t terms = streaming ? (history_frames > 1 ? 2 : 0) : std::max<int64_t>(history_frames - 1, 0);
    change = terms * term + 2 * d * d;
  }
  return tokens * per_token + latent - cached + change;
}

std::vector<RecapBenchRow> bench_recap(const MemoryConfig& config, const RecapBenchOptions& options) {
  config.validate();
  if (options.repeats < 1) throw Error("bench_recap: repeats must be >= 1");
  torch::manual_seed(options.seed);
  // Built as Policy builds it (ordinary parameters, which nn::linear packs once), run as Policy runs the memory:
  // under InferenceMode, no autograd bookkeeping at all.
  RecapCompressor recap(config.recap);
  recap->eval();
  recap->to(options.device);
  c10::InferenceMode inference;
  const auto on = [&](const at::Tensor& t) { return t.to(options.device); };
  // A step's time on a GPU includes its queued kernels.
  const auto ms_since = [&](Clock::time_point t0) {
    core::synchronize(options.device);
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  };
  const auto& o = config.recap;
  const int64_t P = o.tokens_per_frame(), D = o.d_clip();
  std::vector<RecapBenchRow> rows;
  for (int64_t T : options.history_lengths) {
    if (T < 1) throw Error("bench_recap: history lengths must be >= 1");
    RecapBenchRow row;
    row.history = T;
    const at::Tensor frames = on(torch::randn({1, T, P, D}));

    // Full recomputation: the whole history through the compressor each step.
    HistoryBatch h{frames, on(torch::ones({1, T}, torch::kBool)), on(torch::arange(T, torch::kLong).unsqueeze(0))};
    // Streaming: hold exactly T frames (cap T, so every further step overwrites one slot) and time
    // append + memory. T = 1 restarts the episode each step.
    StreamingRecap s(recap, std::max<int64_t>(T, 2));
    if (T >= 2)
      for (int64_t t = 0; t < T; ++t) s.append(frames.select(1, t));
    const at::Tensor x = on(torch::randn({1, P, D}));
    // One step of each mode: the whole history through the compressor, or one frame appended and the memory read.
    const auto full_step = [&] { recap(h); };
    const auto stream_step = [&] {
      if (T == 1) s.reset();
      s.append(x);
      s.memory();
    };
    // The two modes alternate step by step so that both see the same machine load; run 0 is the warm-up.
    std::vector<double> full, stream;
    for (int64_t r = 0; r <= options.repeats; ++r) {
      auto t0 = Clock::now();
      full_step();
      const double full_ms = ms_since(t0);
      t0 = Clock::now();
      stream_step();
      const double stream_ms = ms_since(t0);
      if (r == 0) continue;
      full.push_back(full_ms);
      stream.push_back(stream_ms);
    }
    if (s.size() != T) throw Error("bench_recap: streaming held " + std::to_string(s.size()) + " frames, expected " +
                                   std::to_string(T));
    row.full_ops = core::take_op_census(full_step).total.ops;
    row.stream_ops = core::take_op_census(stream_step).total.ops;

    row.full_ms = median_ms(full);
    row.stream_ms = median_ms(stream);
    row.full_flops = recap_step_flops(o, T, false);
    row.stream_flops = recap_step_flops(o, T, true);
    row.full_gflops = row.full_flops / (row.full_ms * 1e6);
    row.stream_gflops = row.stream_flops / (row.stream_ms * 1e6);
    row.speedup = row.full_ms / row.stream_ms;
    rows.push_back(row);
  }
  return rows;
}

}  // namespace mvam::memory
