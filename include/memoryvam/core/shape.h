#pragma once
// Shape checks at module boundaries (DESIGN.md convention 2).
//
//   mvam::check_shape(x, {B, -1, 512}, "history");   // -1 matches any size
//
// A mismatch throws mvam::Error naming the tensor, the expected and the actual shape.
#include <cstdint>
#include <initializer_list>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

namespace mvam {

/// Throws mvam::Error unless `t` has exactly `expected.size()` dims and each expected size is -1 or equal.
void check_shape(const at::Tensor& t, const std::vector<int64_t>& expected, const std::string& name);

/// Throws mvam::Error unless `t` has `dims` dimensions.
void check_dim(const at::Tensor& t, int64_t dims, const std::string& name);

/// Throws mvam::Error when `t` holds a NaN or an infinity.
void check_finite(const at::Tensor& t, const std::string& name);

/// Formats a shape as "[2, 3, 4]".
std::string shape_string(at::IntArrayRef sizes);

}  // namespace mvam
