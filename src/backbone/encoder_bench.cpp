#include "memoryvam/backbone/encoder_bench.h"

#include <algorithm>
#include <chrono>
#include <functional>

#include <torch/torch.h>

#include "memoryvam/backbone/clip_encoders.h"
#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/core/error.h"

namespace mvam::backbone {

int64_t clip_vision_flops(const ClipVisionOptions& o) {
  const int64_t w = o.width(), n = o.num_tokens(), p = o.patch_size(), l = o.num_layers();
  const int64_t mlp = o.mlp_width() > 0 ? o.mlp_width() : 4 * w;
  const int64_t patches = 2 * (n - 1) * w * 3 * p * p;
  const int64_t layer = 2 * n * w * 3 * w + 2 * 2 * n * n * w + 2 * n * w * w + 2 * 2 * n * w * mlp;
  return patches + l * layer + 2 * w * o.embed_dim();
}

std::vector<EncoderBenchRow> bench_encoders(const EncoderBenchOptions& options) {
  if (options.repeats < 1) throw Error("bench encoder: repeats must be >= 1");
  if (options.frame_size < 8) throw Error("bench encoder: frame_size must be >= 8");
  torch::manual_seed(options.seed);
  const auto vit_options = ClipVisionOptions::vit_b32();
  ClipVision vit(vit_options);  // ordinary parameters, as a loaded encoder has (nn::linear packs them once)
  vit->eval();
  c10::InferenceMode guard;
  const RandomConvFrameEncoder conv;
  const int64_t flops = clip_vision_flops(vit_options);
  using Clock = std::chrono::steady_clock;
  std::vector<EncoderBenchRow> rows;
  for (const int64_t b : options.batches) {
    if (b < 1) throw Error("bench encoder: batch sizes must be >= 1");
    const at::Tensor frames =
        torch::randint(0, 256, {b, options.frame_size, options.frame_size, 3}, torch::kLong).to(torch::kByte);
    const at::Tensor pixels = clip_preprocess(frames, vit_options.image_size());
    const std::vector<std::pair<std::string, std::function<void()>>> runs = {
        {"clip_vit_b32", [&] { vit->forward(pixels); }},
        {"clip_vit_b32+preprocess", [&] { vit->forward(clip_preprocess(frames, vit_options.image_size())); }},
        {"random_conv", [&] { conv.encode(frames); }},
    };
    std::vector<std::vector<double>> ms(runs.size());
    for (int64_t r = 0; r <= options.repeats; ++r)
      for (size_t i = 0; i < runs.size(); ++i) {
        const auto t0 = Clock::now();
        runs[i].second();
        if (r > 0) ms[i].push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
      }
    for (size_t i = 0; i < runs.size(); ++i) {
      std::sort(ms[i].begin(), ms[i].end());
      EncoderBenchRow row;
      row.encoder = runs[i].first;
      row.batch = b;
      row.ms_per_call = ms[i][ms[i].size() / 2];
      row.ms_per_frame = row.ms_per_call / static_cast<double>(b);
      row.flops_per_frame = runs[i].first == "random_conv" ? 0 : flops;
      row.gflops_per_s = row.flops_per_frame ? row.flops_per_frame / (row.ms_per_frame * 1e6) : 0.0;
      rows.push_back(row);
    }
  }
  return rows;
}

}  // namespace mvam::backbone
