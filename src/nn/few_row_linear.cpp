#include "memoryvam/nn/few_row_linear.h"

#include <cstring>
#include <string>
#include <vector>

#include <ATen/record_function.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "nn/simd.h"

namespace mvam::nn {

namespace {

constexpr const char* kLinearOpName = "mvam::few_row_linear";  // core::kKernelOpPrefix + its own name

#if defined(__x86_64__)
using simd::F16;

// The helpers are AVX-512 code too (they pass 64-byte vectors among themselves, which needs the target on both
// sides of a call); they only ever inline into few_row_linear_avx512.
#define MVAM_LINEAR_INLINE inline __attribute__((always_inline, target("avx512f")))

MVAM_LINEAR_INLINE F16 load16(const float* p) {
  F16 r;
  std::memcpy(&r, p, sizeof r);
  return r;
}

MVAM_LINEAR_INLINE float sum16(F16 x) {
  float a[16];
  std::memcpy(a, &x, sizeof a);
  float h[8];
  for (int i = 0; i < 8; ++i) h[i] = a[i] + a[i + 8];
  return ((h[0] + h[4]) + (h[2] + h[6])) + ((h[1] + h[5]) + (h[3] + h[7]));
}

// y[r, c] = x[r] · w[c] (+ b[c]) for R rows and C weight rows, K a multiple of 16; the R × C accumulators stay in
// registers while x and w stream through once.
template <int R, int C>
MVAM_LINEAR_INLINE void tile(const float* x, int64_t x_row, const float* w, int64_t K, const float* b, float* y,
                             int64_t y_row) {
  F16 acc[R][C];
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) acc[r][c] = F16{};
  for (int64_t k = 0; k < K; k += 16) {
    F16 wk[C];
    for (int c = 0; c < C; ++c) {
      wk[c] = load16(w + c * K + k);
      // The next C weight rows, one cache line per row and step: the weights stream from memory (the paper
      // Recap's 31.5 MB per step do not fit a cache), and the hardware prefetcher alone fell behind.
      __builtin_prefetch(w + (C + c) * K + k);
    }
    for (int r = 0; r < R; ++r) {
      const F16 xk = load16(x + r * x_row + k);
      for (int c = 0; c < C; ++c) acc[r][c] += xk * wk[c];
    }
  }
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) y[r * y_row + c] = sum16(acc[r][c]) + (b ? b[c] : 0.0f);
}

// Every row against C weight rows: four rows per tile, then the 1–3 left.
template <int C>
MVAM_LINEAR_INLINE void all_rows(int64_t rows, const float* x, int64_t K, const float* w, const float* b, float* y,
                                 int64_t N) {
  int64_t r = 0;
  for (; r + 4 <= rows; r += 4) tile<4, C>(x + r * K, K, w, K, b, y + r * N, N);
  const float* xr = x + r * K;
  float* yr = y + r * N;
  switch (rows - r) {
    case 3: tile<3, C>(xr, K, w, K, b, yr, N); break;
    case 2: tile<2, C>(xr, K, w, K, b, yr, N); break;
    case 1: tile<1, C>(xr, K, w, K, b, yr, N); break;
    default: break;
  }
}

// Four weight rows at a time (their 4 × K floats stay in L1 while the rows pass), then the 1–3 left.
__attribute__((target("avx512f"))) void few_row_linear_avx512(int64_t rows, int64_t N, int64_t K, const float* x,
                                                              const float* w, const float* b, float* y) {
  int64_t n = 0;
  for (; n + 4 <= N; n += 4) all_rows<4>(rows, x, K, w + n * K, b ? b + n : nullptr, y + n, N);
  for (; n < N; ++n) all_rows<1>(rows, x, K, w + n * K, b ? b + n : nullptr, y + n, N);
}
#endif

}  // namespace

bool few_row_linear_supported() {
#if defined(__x86_64__)
  static const bool has = __builtin_cpu_supports("avx512f");
  return has;
#else
  return false;
#endif
}

bool few_row_linear_applies(const at::Tensor& x, const at::Tensor& weight) {
  if (!few_row_linear_supported() || !x.defined() || !weight.defined() || x.dim() < 1 || weight.dim() != 2) return false;
  const auto cpu_float = [](const at::Tensor& t) {
    return t.device().is_cpu() && t.scalar_type() == torch::kFloat && t.layout() == torch::kStrided;
  };
  const int64_t K = weight.size(1);
  if (!cpu_float(x) || !cpu_float(weight) || !weight.is_contiguous() || x.size(-1) != K || K % 16 != 0) return false;
  if (x.numel() / K > kFewRowLinearMaxRows) return false;
  return !(at::GradMode::is_enabled() && (x.requires_grad() || weight.requires_grad()));
}

at::Tensor few_row_linear(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias) {
  if (!few_row_linear_applies(x, weight))
    throw Error("few_row_linear: needs an AVX-512 CPU, float32 CPU tensors x [..., K] with at most " +
                std::to_string(kFewRowLinearMaxRows) + " rows and weight [N, K] contiguous with K a multiple of 16, "
                "and no gradient to record (use the layer's forward otherwise)");
  const int64_t K = weight.size(1), N = weight.size(0);
  if (bias.defined() && (bias.numel() != N || !bias.is_contiguous() || bias.scalar_type() != torch::kFloat))
    throw Error("few_row_linear: bias must be a contiguous float32 [N = " + std::to_string(N) + "]");
  const int64_t R = x.numel() / K;
  // An operator to a profiler or a census (core/op_census.h), with its FLOPs as the last input.
  at::RecordFunction record(at::RecordScope::FUNCTION);
  std::vector<c10::IValue> recorded;
  if (record.isActive()) {
    if (record.needsInputs()) recorded = {x, weight, 2.0 * static_cast<double>(R * K * N)};
    record.before(kLinearOpName, &recorded);
  }
  const at::Tensor rows = x.reshape({R, K}).contiguous();
  std::vector<int64_t> out_sizes = x.sizes().vec();
  out_sizes.back() = N;
  at::Tensor y = torch::empty(out_sizes, x.options());
#if defined(__x86_64__)
  few_row_linear_avx512(R, N, K, rows.data_ptr<float>(), weight.data_ptr<float>(),
                        bias.defined() ? bias.data_ptr<float>() : nullptr, y.data_ptr<float>());
#endif
  if (record.isActive() && record.needsOutputs()) record.setOutputs(std::vector<c10::IValue>{y});
  return y;
}

at::Tensor linear(const torch::nn::Linear& layer, const at::Tensor& x) {
  if (few_row_linear_applies(x, layer->weight)) return few_row_linear(x, layer->weight, layer->bias);
  return layer.ptr()->forward(x);
}

}  // namespace mvam::nn
