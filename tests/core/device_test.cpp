// core/device.h: run.device and train.precision, checked against this libtorch and machine.
#include <gtest/gtest.h>

#include <torch/cuda.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "support/error_of.h"

using mvam::test::error_of;

namespace mvam::core {
namespace {

Config with(const std::string& device, const std::string& precision = "fp32") {
  return Config::from_string("[run]\ndevice = \"" + device + "\"\n[train]\nprecision = \"" + precision + "\"\n", "t");
}

TEST(Device, CpuIsTheDefaultAndAnUnknownNameIsRefused) {
  EXPECT_TRUE(device_from_config(Config::from_string("[run]\nseed = 0\n", "t")).is_cpu());
  EXPECT_TRUE(device_from_config(with("cpu")).is_cpu());
  EXPECT_NE(error_of([] { parse_device("gpu"); }).find("run.device = \"gpu\" must be"), std::string::npos);
  EXPECT_NE(error_of([] { parse_device("cuda:x"); }).find("must be a number"), std::string::npos);
}

TEST(Device, AGpuThatIsNotThereIsOneLineNamingTheKeyAndTheFix) {
  if (torch::cuda::is_available()) GTEST_SKIP() << "this machine has a CUDA device";
  const std::string m = error_of([] { device_from_config(with("cuda")); });
  EXPECT_NE(m.find("run.device = \"cuda\" but this libtorch sees no CUDA device"), std::string::npos) << m;
  EXPECT_NE(m.find("set run.device = \"cpu\""), std::string::npos) << m;
  EXPECT_NE(error_of([] { parse_device("cuda:1"); }).find("no CUDA device"), std::string::npos);
}

TEST(Device, Bf16IsForCudaRunsAndOtherPrecisionsAreRefused) {
  EXPECT_EQ(precision_from_config(with("cpu")), Precision::kFp32);
  EXPECT_NE(error_of([] { precision_from_config(with("cpu", "bf16")); }).find("runs on CUDA only"), std::string::npos);
  EXPECT_NE(error_of([] { precision_from_config(with("cpu", "fp16")); }).find("must be \"fp32\" or \"bf16\""),
            std::string::npos);
  AutocastGuard nothing(Precision::kBf16, c10::Device(c10::kCPU));  // a CPU run: no autocast, nothing to undo
}

}  // namespace
}  // namespace mvam::core
