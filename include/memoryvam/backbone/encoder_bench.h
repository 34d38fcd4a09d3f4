#pragma once
// Cost of the frozen frame encoders per camera frame, as `memoryvam bench encoder` reports it: CLIP ViT-B/32
// (random weights: the cost does not depend on their values) with and without its preprocessing, and the built-in
// random_conv encoder, at each batch size, against the FLOP count.
#include <cstdint>
#include <string>
#include <vector>

#include "memoryvam/backbone/clip_vision.h"

namespace mvam::backbone {

/// Floating-point operations (a multiply-add counts 2) of one image through the vision tower: patch embedding,
/// per layer the q/k/v, scores, weighted sum, output and MLP matmuls, and the projection (LayerNorms, softmax and
/// additions ignored). ViT-B/32: 8.82 GFLOP (the 4.4 G multiply-adds usually quoted).
int64_t clip_vision_flops(const ClipVisionOptions& options);

struct EncoderBenchOptions {
  std::vector<int64_t> batches{1, 16};
  /// Timed calls per row (after one warm-up call); the median is reported.
  int64_t repeats = 10;
  /// Side of the square uint8 frames fed to the encoders (membench renders 128×128).
  int64_t frame_size = 128;
  uint64_t seed = 0;
};

struct EncoderBenchRow {
  std::string encoder;  ///< "clip_vit_b32", "clip_vit_b32+preprocess", "random_conv"
  int64_t batch = 0;
  double ms_per_call = 0, ms_per_frame = 0;
  int64_t flops_per_frame = 0;  ///< 0 where not counted (random_conv)
  double gflops_per_s = 0;
};

/// Runs on the CPU in inference mode; the rows of one batch size alternate call by call so they share the load.
std::vector<EncoderBenchRow> bench_encoders(const EncoderBenchOptions& options = {});

}  // namespace mvam::backbone
