#include "memoryvam/core/allocator.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <vector>

namespace mvam::core {
namespace {

// One "model step": 32 MiB of activations alive at once, then all freed, as a forward pass does.
int64_t faults_of_one_step() {
  const int64_t before = minor_page_faults();
  std::vector<at::Tensor> live;
  for (int i = 0; i < 8; ++i) live.push_back(torch::ones({1024 * 1024}));
  return minor_page_faults() - before;
}

TEST(Allocator, ConfiguredHeapReusesFreedActivationsWithoutFaultingThemInAgain) {
  // glibc's defaults trim the freed top of the heap after each step, so the next step faults it in again.
  int64_t by_default = 0;
  for (int i = 0; i < 3; ++i) by_default = faults_of_one_step();
  const AllocatorSettings s = configure_allocator();
  ASSERT_TRUE(s.configured) << "MVAM_DEFAULT_MALLOC is set in this environment";
  EXPECT_EQ(s.mmap_threshold, int64_t{32} << 20);
  EXPECT_EQ(allocator_settings().trim_threshold, int64_t{256} << 20);
  int64_t configured = 0;
  for (int i = 0; i < 3; ++i) configured = faults_of_one_step();
  std::printf("page faults per 32 MiB step: %lld with glibc's defaults, %lld configured\n",
              static_cast<long long>(by_default), static_cast<long long>(configured));
  // 32 MiB is 8192 pages; a step that reuses the kept heap touches at most a few new ones.
  EXPECT_LT(configured, 64);
}

}  // namespace
}  // namespace mvam::core
