#include "memoryvam/core/shape.h"

#include <sstream>

#include <ATen/ATen.h>

#include "memoryvam/core/error.h"

namespace mvam {

std::string shape_string(at::IntArrayRef sizes) {
  std::ostringstream s;
  s << '[';
  for (size_t i = 0; i < sizes.size(); ++i) s << (i ? ", " : "") << sizes[i];
  s << ']';
  return s.str();
}

static std::string expected_string(const std::vector<int64_t>& e) {
  std::ostringstream s;
  s << '[';
  for (size_t i = 0; i < e.size(); ++i) {
    s << (i ? ", " : "");
    if (e[i] < 0) s << '*'; else s << e[i];
  }
  s << ']';
  return s.str();
}

void check_shape(const at::Tensor& t, const std::vector<int64_t>& expected, const std::string& name) {
  if (!t.defined()) throw Error(name + ": tensor is undefined, expected shape " + expected_string(expected));
  bool ok = t.dim() == static_cast<int64_t>(expected.size());
  for (size_t i = 0; ok && i < expected.size(); ++i) ok = expected[i] < 0 || expected[i] == t.size(i);
  if (!ok)
    throw Error(name + ": expected shape " + expected_string(expected) + ", got " + shape_string(t.sizes()));
}

void check_dim(const at::Tensor& t, int64_t dims, const std::string& name) {
  if (!t.defined() || t.dim() != dims)
    throw Error(name + ": expected " + std::to_string(dims) + " dims, got " +
                (t.defined() ? shape_string(t.sizes()) : std::string("undefined")));
}

void check_finite(const at::Tensor& t, const std::string& name) {
  if (t.is_floating_point() && !at::isfinite(t).all().item<bool>())
    throw Error(name + ": contains NaN or Inf values; check the input (sensor dropout?) or the normalisation stats");
}

}  // namespace mvam
