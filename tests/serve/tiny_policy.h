#pragma once
// The serve tests' policy: the tiny preset with every zero-initialised parameter (adaLN-Zero gates, output
// projections) given small random values, so that actions depend on the frames and the memory. A freshly built
// policy plans the same chunk whatever it sees, which would make every "equals a direct run" check vacuous.
#include <string>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/policy/policy.h"
#include "support/fixture.h"

namespace mvam::test {

inline policy::Policy serve_tiny_policy(const std::string& instruction = kBowl) {
  policy::Policy p = policy::Policy::from_config(core::Config::load_preset("tiny"), {instruction});
  torch::NoGradGuard no_grad;
  torch::manual_seed(16);
  for (auto& t : p.model()->parameters())
    if (t.numel() > 0 && t.abs().max().item<double>() == 0.0) t.normal_(0.0, 0.05);
  return p;
}

}  // namespace mvam::test
