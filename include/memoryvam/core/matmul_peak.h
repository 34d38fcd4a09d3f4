#pragma once
// The machine's achievable matmul rate, measured in this process: the yardstick the benchmarks print their
// GFLOP/s against (a number quoted from elsewhere would hide a slow BLAS, a loaded machine or thread settings).
//
//   const auto peak = mvam::core::measure_matmul_peak();   // e.g. {1024, 131.2 GFLOP/s}
#include <cstdint>
#include <functional>

#include <c10/core/Device.h>

namespace mvam::core {

struct MatmulPeak {
  int64_t size = 0;      ///< n of the n×n by n×n float32 product
  double gflops = 0;     ///< 2n³ / median time
};

/// Median rate of `repeats` n×n float32 matmuls after one warm-up, with libtorch's and BLAS's current threads, on
/// `device` (a GPU's rate needs a larger n than the CPU's 1024: matmul_peak_size picks one per device).
MatmulPeak measure_matmul_peak(int64_t n = 1024, int repeats = 10, const c10::Device& device = c10::Device(c10::kCPU));
/// The rate of `product`, an n×n by n×n float32 matmul of the caller's own, timed as measure_matmul_peak times
/// libtorch's (one warm-up call, the median of `repeats`, the device synchronised before each clock read).
MatmulPeak measure_matmul_rate(int64_t n, int repeats, const std::function<void()>& product,
                               const c10::Device& device = c10::Device(c10::kCPU));
/// The n that measures `device`'s rate: 1024 on the CPU, 8192 on a GPU.
int64_t matmul_peak_size(const c10::Device& device);

}  // namespace mvam::core
