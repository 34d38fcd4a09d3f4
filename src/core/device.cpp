#include "memoryvam/core/device.h"

#include <ATen/autocast_mode.h>
#include <torch/cuda.h>
#include <torch/version.h>

#include "memoryvam/core/error.h"

namespace mvam::core {

c10::Device parse_device(const std::string& text, const std::string& what) {
  const bool cuda = text == "cuda" || text.rfind("cuda:", 0) == 0;
  if (text != "cpu" && !cuda)
    throw Error(what + " = \"" + text + "\" must be \"cpu\", \"cuda\" or \"cuda:N\"");
  if (!cuda) return c10::Device(c10::kCPU);
  int64_t index = -1;
  if (text.size() > 5) {
    const std::string n = text.substr(5);
    if (n.empty() || n.find_first_not_of("0123456789") != std::string::npos || n.size() > 4)
      throw Error(what + " = \"" + text + "\": the GPU index after \"cuda:\" must be a number");
    index = std::stoll(n);
  }
  const int64_t count = torch::cuda::is_available() ? static_cast<int64_t>(torch::cuda::device_count()) : 0;
  if (count == 0)
    throw Error(what + " = \"" + text + "\" but this libtorch sees no CUDA device (a CPU-only build or no GPU); set " +
                what + " = \"cpu\", or build against a CUDA libtorch (docs/training.md)");
  if (index >= count)
    throw Error(what + " = \"" + text + "\" but this machine has " + std::to_string(count) + " CUDA device(s), cuda:0.." +
                "cuda:" + std::to_string(count - 1));
  return index < 0 ? c10::Device(c10::kCUDA) : c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(index));
}

c10::Device device_from_config(const Config& cfg) { return parse_device(cfg.get_or<std::string>("run.device", "cpu")); }

void synchronize(const c10::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize(device.has_index() ? device.index() : -1);
}

Precision precision_from_config(const Config& cfg) {
  const std::string p = cfg.get_or<std::string>("train.precision", "fp32");
  if (p == "fp32") return Precision::kFp32;
  if (p != "bf16") throw Error("train.precision = \"" + p + "\" must be \"fp32\" or \"bf16\"");
  if (!device_from_config(cfg).is_cuda())
    throw Error("train.precision = \"bf16\" runs on CUDA only (autocast to bfloat16); set run.device = \"cuda\" or "
                "train.precision = \"fp32\"");
  return Precision::kBf16;
}

// libtorch 2.4 renamed the CUDA autocast calls after the device type they take.
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
#define MVAM_AUTOCAST_BY_DEVICE 1
#endif

AutocastGuard::AutocastGuard(Precision precision, const c10::Device& device) {
  if (precision != Precision::kBf16 || !device.is_cuda()) return;
#ifdef MVAM_AUTOCAST_BY_DEVICE
  previous_enabled_ = at::autocast::is_autocast_enabled(at::kCUDA);
  at::autocast::set_autocast_dtype(at::kCUDA, at::kBFloat16);
  at::autocast::set_autocast_enabled(at::kCUDA, true);
#else
  previous_enabled_ = at::autocast::is_enabled();
  at::autocast::set_autocast_gpu_dtype(at::kBFloat16);
  at::autocast::set_enabled(true);
#endif
  at::autocast::increment_nesting();
  active_ = true;
}

AutocastGuard::~AutocastGuard() {
  if (!active_) return;
  // Leaving the outermost autocast region drops the cache of bf16 weight copies (as torch.autocast's __exit__).
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
#ifdef MVAM_AUTOCAST_BY_DEVICE
  at::autocast::set_autocast_enabled(at::kCUDA, previous_enabled_);
#else
  at::autocast::set_enabled(previous_enabled_);
#endif
}

}  // namespace mvam::core
