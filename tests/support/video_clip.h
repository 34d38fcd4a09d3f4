#pragma once
// Shared inputs for the video backbone tests (UNet and DiT): random clips and randomly perturbed weights.
#include <cstdint>

#include <torch/torch.h>

#include "memoryvam/backbone/video_backbone.h"

namespace mvam::test {

/// A random clip: context [B, r, C, h, w], future [B, H_v, C, h, w] and its conditioning.
struct VideoClip {
  at::Tensor context, future;
  backbone::VideoConditioning cond;
};

/// Random clip for a backbone's options (anything with `shape` and `text_dim`): 5 text tokens, the last one of row 0
/// masked out, and 4 memory tokens of width 32 (the tiny preset's recap.dim).
template <class Options>
VideoClip make_clip(const Options& o, int64_t b, uint64_t seed) {
  auto gen = at::detail::createCPUGenerator(seed);
  const auto& s = o.shape;
  VideoClip c;
  c.context = torch::randn({b, s.context_frames, s.channels, s.height, s.width}, gen, torch::kFloat) * 0.5;
  c.future = torch::randn({b, s.future_frames, s.channels, s.height, s.width}, gen, torch::kFloat) * 0.5;
  c.cond.text_tokens = torch::randn({b, 5, o.text_dim}, gen, torch::kFloat);
  c.cond.text_mask = torch::ones({b, 5}, torch::kBool);
  c.cond.text_mask[0][4] = false;
  c.cond.memory = torch::randn({b, 4, 32}, gen, torch::kFloat);
  c.cond.memory_mask = torch::ones({b, 4}, torch::kBool);
  return c;
}

/// Every parameter perturbed at random, so no zero-initialised path hides a missing effect.
inline void randomize(torch::nn::Module& m, uint64_t seed) {
  torch::NoGradGuard g;
  auto gen = at::detail::createCPUGenerator(seed);
  for (auto& p : m.parameters()) p.add_(torch::randn(p.sizes(), gen, torch::kFloat) * 0.05);
}

}  // namespace mvam::test
