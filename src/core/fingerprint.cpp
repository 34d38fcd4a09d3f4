#include "memoryvam/core/fingerprint.h"

#include <cstdio>

#include <torch/torch.h>

#include "memoryvam/core/module_io.h"
#include "memoryvam/core/shape.h"

namespace mvam::core {

std::string module_fingerprint(const torch::nn::Module& module) {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&h](const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  };
  // module_state is ordered by name, so the fingerprint does not depend on registration order.
  for (const auto& [name, t] : module_state(module)) {
    const std::string meta = name + shape_string(t.sizes()) + std::string(c10::toString(t.scalar_type()));
    mix(meta.data(), meta.size());
    const at::Tensor c = t.to(at::kCPU).contiguous();
    mix(c.data_ptr(), c.nbytes());
  }
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  return hex;
}

}  // namespace mvam::core
