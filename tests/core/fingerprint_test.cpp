#include "memoryvam/core/fingerprint.h"

#include <torch/torch.h>

#include "support/fixture.h"

namespace mvam::core {
namespace {

TEST(Fingerprint, FollowsTheWeightsNotTheObject) {
  torch::manual_seed(0);
  torch::nn::Linear a(3, 2);
  torch::nn::Linear b(3, 2);
  EXPECT_NE(module_fingerprint(*a), module_fingerprint(*b));
  {
    torch::NoGradGuard no_grad;
    b->weight.copy_(a->weight);
    b->bias.copy_(a->bias);
  }
  EXPECT_EQ(module_fingerprint(*a), module_fingerprint(*b));
  EXPECT_EQ(module_fingerprint(*a).size(), 16u);
  {
    torch::NoGradGuard no_grad;
    b->bias[1] += 1e-6;
  }
  EXPECT_NE(module_fingerprint(*a), module_fingerprint(*b));
}

}  // namespace
}  // namespace mvam::core
