#pragma once
// A linear layer on the CPU from a packed copy of its weight: inference, and training where the BLAS runs one thread.
//
// torch's linear goes to OpenBLAS, which packs the weight again on every call and which this machine's environment
// pins to its AVX2 (Haswell) kernels: 80–110 GFLOP/s at the runtime's 128-row products, 40–75 on a handful of rows,
// where one core does ≈ 230 with AVX-512 (bench/README.md). This kernel packs a weight once — panels of 64 output
// features (16 on AVX2) with the input dimension outermost — keeps the copy while the weight lives unchanged, and
// multiplies tiles of 6 rows by one panel, each input broadcast against the panel's vectors.
//
//   at::Tensor y = mvam::nn::linear(to_q, x);   // to_q(x), by the kernel where packed_linear_applies
//
// packed_linear itself records no autograd graph. Each output is its bias plus the products in input order, one
// fused multiply-add each, summed by one thread: the same bits on every call, for any thread count, row count or
// batch (a row's result does not depend on the rows beside it), and on AVX-512 and AVX2. The BLAS sums in another
// order, so the kernel equals torch's linear to float rounding (tests/nn/packed_linear_test.cpp).
//
// Training: where the BLAS runs one thread (the memoryvam CLI's default, and the reproduce's lanes), nn::linear trains
// through the kernel: an autograd function whose backward computes dX = dY W and dW = dYᵀ X as packed products too
// (1.2–1.9× torch's forward and backward at training shapes, bench/README.md). With two BLAS threads OpenBLAS uses
// both cores and is faster (0.7–0.9×), so torch's Linear trains there.
//
// The packed copies cost memory: as much again as the weights used this way (packed_weight_cache_stats()). A copy
// is repacked when its weight changes (its version counter moves); a freed weight's copy goes at the next packing
// of any weight, or with clear_packed_weight_cache().
#include <cstdint>

#include <ATen/core/Tensor.h>
#include <torch/nn/modules/linear.h>

#include "memoryvam/core/matmul_peak.h"
#include "memoryvam/nn/simd_limit.h"

namespace mvam::nn {

/// Whether this CPU runs packed_linear at `limit` (AVX-512F, or AVX2 with FMA; kPortable never).
bool packed_linear_supported(SimdLimit limit = SimdLimit::kWidest);

/// Whether packed_linear computes x Wᵀ + b: a supported CPU, float32 CPU tensors, x [..., K] against a contiguous
/// weight [N, K] (not an inference tensor: its version counter tells the cache when it changed), and no gradient to
/// record.
bool packed_linear_applies(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias = {},
                           SimdLimit limit = SimdLimit::kWidest);

/// x [..., K], weight [N, K], bias [N] or undefined. Returns [..., N], contiguous.
at::Tensor packed_linear(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias,
                         SimdLimit limit = SimdLimit::kWidest);

/// Whether nn::linear trains x Wᵀ + b through the kernel: a gradient to record, the BLAS on one thread, and
/// otherwise what packed_linear takes.
bool packed_linear_trains(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias = {});

/// layer(x): packed_linear where it applies, its autograd function where packed_linear_trains, the layer's own
/// forward otherwise.
at::Tensor linear(const torch::nn::Linear& layer, const at::Tensor& x);

/// The packed copies held now: how many weights and their bytes.
struct PackedWeightCacheStats {
  int64_t weights = 0;
  int64_t bytes = 0;
};
PackedWeightCacheStats packed_weight_cache_stats();

/// Drops every packed copy (they are made again on the next call that needs one).
void clear_packed_weight_cache();

/// The yardstick for the benchmarks' rates: on a CPU packed_linear runs on, the faster of libtorch's sgemm
/// (core::measure_matmul_peak, its BLAS threads as they are now) and packed_linear at n × n by n × n, one thread;
/// elsewhere libtorch's alone.
core::MatmulPeak measure_best_matmul_peak(const c10::Device& device = c10::Device(c10::kCPU));

}  // namespace mvam::nn
