#pragma once
// Random values for every parameter of a module: adaLN-Zero starts each block as the identity (its gates are 0), so
// a test that needs every input to reach the output gives every weight a random value first.
#include <cstdint>

#include <torch/nn/module.h>
#include <torch/utils.h>

namespace mvam::test {

inline void randomise(torch::nn::Module& m, uint64_t seed, double scale = 0.3) {
  torch::manual_seed(seed);
  torch::NoGradGuard no_grad;
  for (auto& p : m.parameters()) p.copy_(torch::randn_like(p) * scale);
}

}  // namespace mvam::test
