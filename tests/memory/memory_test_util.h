#pragma once
// Helpers shared by the memory tests: small module options and a max-difference printer.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include "memoryvam/memory/memory_config.h"

namespace mvam::memory::test {

/// Max |a − b| (shapes must match).
inline double max_diff(const at::Tensor& a, const at::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  if (a.numel() == 0) return 0.0;
  return (a.to(torch::kDouble) - b.to(torch::kDouble)).abs().max().item<double>();
}

/// A small compressor: D_clip 16, K 4, d 32, L 2, 2 heads of 16, FFN ×2.
inline RecapOptions small_recap(int64_t tokens_per_frame = 1) {
  return RecapOptions().d_clip(16).tokens_per_frame(tokens_per_frame).t_hist(64).num_queries(4).dim(32)
      .num_layers(2).num_heads(2).head_dim(16).ffn_mult(2);
}

}  // namespace mvam::memory::test
