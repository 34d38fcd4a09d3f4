#pragma once
// Where a run computes: `run.device` ("cpu", "cuda", "cuda:N") and `train.precision` ("fp32", "bf16"), checked
// against what this libtorch build and this machine have, so that asking for a GPU that is not there is one line
// naming the key and the fix, not a libtorch backtrace at the first tensor.
//
//   const c10::Device device = mvam::core::device_from_config(cfg);   // throws without the GPU asked for
//   model->to(device);
#include <string>

#include <c10/core/Device.h>

#include "memoryvam/core/config.h"

namespace mvam::core {

/// Parses "cpu", "cuda" or "cuda:N" and checks the machine has it; `what` names the setting in the error.
c10::Device parse_device(const std::string& text, const std::string& what = "run.device");
/// The device `run.device` names (CPU when the key is absent, e.g. in configs of older checkpoints).
c10::Device device_from_config(const Config& cfg);

/// Waits for the work queued on a CUDA device (before reading a clock); nothing on the CPU.
void synchronize(const c10::Device& device);

/// Training arithmetic: fp32 everywhere, or bf16 autocast of the forward with fp32 weights, gradients and AdamW.
enum class Precision { kFp32, kBf16 };
/// `train.precision` ("fp32" when absent); "bf16" needs a CUDA run.device.
Precision precision_from_config(const Config& cfg);

/// While alive: the forward passes on CUDA run under autocast to bfloat16 (matmuls and convolutions in bf16, the
/// rest in fp32, as torch.autocast does). Does nothing for kFp32 or a CPU device.
class AutocastGuard {
 public:
  AutocastGuard(Precision precision, const c10::Device& device);
  ~AutocastGuard();
  AutocastGuard(const AutocastGuard&) = delete;
  AutocastGuard& operator=(const AutocastGuard&) = delete;

 private:
  bool active_ = false;
  bool previous_enabled_ = false;
};

}  // namespace mvam::core
