#pragma once
// Shared test helpers: tolerance comparisons that print the max difference, the tiny preset as the policy tests
// configure it, the instruction they condition on, temporary folders.
#include <gtest/gtest.h>

#include <filesystem>
#include <random>
#include <string>

#include <ATen/ATen.h>

#include "memoryvam/core/config.h"
#include "support/temp_dir.h"

namespace mvam::test {

/// The bowl→plate task's instruction: the language the policy and server tests condition on.
inline const std::string kBowl = "pick up the bowl and place it back on the plate";

/// The tiny preset with run.backbone and run.variant set.
inline core::Config tiny_config(const std::string& backbone = "unet", const std::string& variant = "full") {
  core::Config cfg = core::Config::load_preset("tiny");
  cfg.set("run.backbone=\"" + backbone + "\"");
  cfg.set("run.variant=\"" + variant + "\"");
  return cfg;
}

/// Max |a - b| over all elements (both converted to double).
inline double max_abs_diff(const at::Tensor& a, const at::Tensor& b) {
  if (a.numel() == 0) return 0.0;
  return (a.to(at::kDouble) - b.to(at::kDouble)).abs().max().item<double>();
}

/// Asserts equal shapes and max |a - b| <= atol + rtol * max|b|, printing the difference.
inline ::testing::AssertionResult all_close(const at::Tensor& a, const at::Tensor& b, double atol = 1e-5,
                                            double rtol = 0.0) {
  if (a.sizes() != b.sizes())
    return ::testing::AssertionFailure() << "shape mismatch " << a.sizes() << " vs " << b.sizes();
  const double d = max_abs_diff(a, b);
  const double bound = atol + rtol * (b.numel() ? b.to(at::kDouble).abs().max().item<double>() : 0.0);
  if (d <= bound) return ::testing::AssertionSuccess() << "max diff " << d;
  return ::testing::AssertionFailure() << "max diff " << d << " > " << bound;
}

}  // namespace mvam::test
