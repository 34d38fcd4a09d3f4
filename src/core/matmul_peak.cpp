#include "memoryvam/core/matmul_peak.h"

#include <algorithm>
#include <chrono>
#include <vector>

#include <torch/torch.h>

#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"

namespace mvam::core {

int64_t matmul_peak_size(const c10::Device& device) { return device.is_cuda() ? 8192 : 1024; }

MatmulPeak measure_matmul_rate(int64_t n, int repeats, const std::function<void()>& product,
                               const c10::Device& device) {
  if (n < 1 || repeats < 1) throw Error("measure_matmul_rate: n and repeats must be positive");
  product();  // warm-up: BLAS threads started, buffers allocated, weights packed
  synchronize(device);
  std::vector<double> seconds;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    product();
    synchronize(device);
    seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(seconds.begin(), seconds.end());
  return {n, 2.0 * static_cast<double>(n) * n * n / seconds[seconds.size() / 2] / 1e9};
}

MatmulPeak measure_matmul_peak(int64_t n, int repeats, const c10::Device& device) {
  if (n < 1 || repeats < 1) throw Error("measure_matmul_peak: n and repeats must be positive");
  torch::NoGradGuard no_grad;
  const at::Tensor a = torch::randn({n, n}).to(device), b = torch::randn({n, n}).to(device);
  at::Tensor c = torch::mm(a, b);
  return measure_matmul_rate(n, repeats, [&] { at::mm_out(c, a, b); }, device);
}

}  // namespace mvam::core
