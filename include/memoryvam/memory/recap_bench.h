#pragma once
// Per-step cost of the Recap Compressor at inference: streaming (StreamingRecap: project the new frame, attend
// over cached keys/values) against full recomputation (RecapCompressor::forward over the whole history).
// Used by `memoryvam bench memory`.
#include <cstdint>
#include <vector>

#include "memoryvam/memory/memory_config.h"

namespace mvam::memory {

/// Floating-point operations (a multiply-add counts 2) of one control step at `history_frames` held frames,
/// batch 1: matmuls only (LayerNorms, softmax and additions are ignored).
/// Full: every frame's input projection and per-layer keys/values, plus the latent path.
/// Streaming: the new frame's projection and keys/values, plus the latent path less the first block's q and own
/// k/v projections, which depend on the learned latents only and are computed at an episode's first step
/// (history_frames = 1) and reused after (tested against the products the compressor runs). With
/// recap.change_sum: plus its terms (full: one per consecutive pair; streaming: two per step) and change_out,
/// and streaming projects the first block's queries every step.
int64_t recap_step_flops(const RecapOptions& options, int64_t history_frames, bool streaming);

struct RecapBenchOptions {
  std::vector<int64_t> history_lengths{1, 50, 200, 600};
  /// Where the compressor runs (run.device).
  c10::Device device{c10::kCPU};
  /// Timed steps per length and mode (after one warm-up step).
  int64_t repeats = 20;
  uint64_t seed = 0;
};

struct RecapBenchRow {
  int64_t history = 0;
  /// Median wall time of one step, milliseconds.
  double full_ms = 0, stream_ms = 0;
  int64_t full_flops = 0, stream_flops = 0;
  double full_gflops = 0, stream_gflops = 0;
  /// full_ms / stream_ms
  double speedup = 0;
  /// Operators one step calls (core/op_census.h; counted once, outside the timed steps).
  int64_t full_ops = 0, stream_ops = 0;
};

/// Runs the benchmark on options.device with randomly initialised weights, batch 1, under c10::InferenceMode (as
/// the policy runtime runs the memory).
std::vector<RecapBenchRow> bench_recap(const MemoryConfig& config, const RecapBenchOptions& options = {});

}  // namespace mvam::memory
