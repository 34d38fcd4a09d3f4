#pragma once
// Shared test helpers: tolerance comparisons that print the max difference, temporary folders.
#include <gtest/gtest.h>

#include <filesystem>
#include <random>
#include <string>

#include <ATen/ATen.h>

#include "support/temp_dir.h"

namespace mvam::test {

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
