#pragma once
// A linear layer's forward for few rows on AVX-512 CPUs, for inference.
//
// The runtime's linears mostly see a handful of rows: the Recap's 16 latents against 384 × 1536 weights, one new
// frame's tokens, an action decoder's 8 action tokens. OpenBLAS (pinned to its AVX2 kernels on this machine, see
// bench/README.md) packs the weight on every call and runs them at 7–110 GFLOP/s; one row goes through its gemv at
// 7. This kernel reads the weight [N, K] where it lies, once per call, four output features by four rows per tile
// of sixteen-float accumulators, and reaches 80–140 GFLOP/s on the same shapes (bench/README.md).
//
//   at::Tensor y = mvam::nn::linear(to_q, x);   // to_q(x), by the kernel where few_row_linear_applies
//
// It records no autograd graph (training keeps torch's Linear) and sums in another order than the BLAS, so it
// equals the reference to float rounding (tests/nn/few_row_linear_test.cpp). Deterministic, one thread.
#include <ATen/core/Tensor.h>
#include <torch/nn/modules/linear.h>

namespace mvam::nn {

/// Rows up to which the kernel beats the BLAS here (measured crossover: 32–48 rows at K = 384).
inline constexpr int64_t kFewRowLinearMaxRows = 32;

/// Whether this CPU can run few_row_linear at all (AVX-512F).
bool few_row_linear_supported();

/// Whether few_row_linear computes x Wᵀ + b: a supported CPU, float32 CPU tensors, at most kFewRowLinearMaxRows
/// rows, K a multiple of 16, a contiguous weight, and no gradient to record.
bool few_row_linear_applies(const at::Tensor& x, const at::Tensor& weight);

/// x [..., K], weight [N, K], bias [N] or undefined. Returns [..., N], contiguous.
at::Tensor few_row_linear(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias);

/// layer(x): few_row_linear where it applies, the layer's own forward otherwise.
at::Tensor linear(const torch::nn::Linear& layer, const at::Tensor& x);

}  // namespace mvam::nn
