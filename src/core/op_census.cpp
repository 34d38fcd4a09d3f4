#include "memoryvam/core/op_census.h"

#include <ATen/record_function.h>

#include <cstring>
#include <memory>
#include <vector>

namespace mvam::core {

OpTally& OpTally::operator+=(const OpTally& o) {
  ops += o.ops;
  flops += o.flops;
  bytes += o.bytes;
  return *this;
}

OpTally OpCensus::scope(const std::string& name) const {
  const auto it = scopes.find(name);
  return it == scopes.end() ? OpTally{} : it->second;
}

namespace {

// The census of this thread while take_op_census runs.
struct CensusState {
  OpCensus* census = nullptr;
  std::vector<std::string> scopes;  // user scopes open, innermost last
  int64_t depth = 0;                // operators under way
  int64_t counted_depth = 0;        // counted operators under way (their inner products are not counted again)
};
thread_local CensusState t_state;

// What the start callback learnt, for the end callback.
struct OpStart : at::ObserverContext {
  bool user_scope = false;
  bool counted = false;
  double flops = 0, flops_per_output = 0, input_bytes = 0;
};

double nbytes(const c10::IValue& v) {
  return v.isTensor() && v.toTensor().defined() ? static_cast<double>(v.toTensor().nbytes()) : 0.0;
}

std::vector<int64_t> sizes(const c10::IValue& v) {
  return v.isTensor() && v.toTensor().defined() ? v.toTensor().sizes().vec() : std::vector<int64_t>{};
}

// 2 × multiply-adds of a matrix product from its operands' shapes; -1 when `name` is not one.
double product_flops(const char* name, c10::ArrayRef<const c10::IValue> in) {
  const auto is = [&](const char* n) { return std::strcmp(name, n) == 0; };
  // The operands that multiply: (a, b) for mm / bmm / mv / dot, (_, a, b) for the add-and-multiply forms.
  const size_t first = (is("aten::addmm") || is("aten::baddbmm") || is("aten::addmv")) ? 1 : 0;
  if (!(first == 1 || is("aten::mm") || is("aten::bmm") || is("aten::mv") || is("aten::dot"))) return -1;
  if (in.size() < first + 2) return 0;
  const auto a = sizes(in[first]), b = sizes(in[first + 1]);
  if (a.empty() || b.empty()) return 0;
  if (is("aten::dot")) return 2.0 * static_cast<double>(a[0]);
  if (is("aten::mv") || is("aten::addmv")) return 2.0 * static_cast<double>(a[0] * a[1]);
  if (is("aten::mm") || is("aten::addmm")) return 2.0 * static_cast<double>(a[0] * a[1] * b[1]);
  return 2.0 * static_cast<double>(a[0] * a[1] * a[2] * b[2]);  // bmm, baddbmm
}

std::unique_ptr<at::ObserverContext> on_start(const at::RecordFunction& fn) {
  CensusState& s = t_state;
  if (!s.census) return nullptr;
  auto ctx = std::make_unique<OpStart>();
  if (fn.scope() == at::RecordScope::USER_SCOPE) {
    ctx->user_scope = true;
    s.scopes.emplace_back(fn.name());
    return ctx;
  }
  OpTally& where = s.census->scopes[s.scopes.empty() ? std::string() : s.scopes.back()];
  if (s.depth == 0) where.ops += 1;
  s.depth += 1;
  if (s.counted_depth > 0) return ctx;
  const auto in = fn.inputs();
  const double product = product_flops(fn.name(), in);
  if (product >= 0) {
    ctx->flops = product;
  } else if (std::strcmp(fn.name(), "aten::convolution") == 0 && in.size() >= 7) {
    // convolution(input, weight, bias, stride, padding, dilation, transposed, ...): weight [C_out, C_in/g, k…]
    // (transposed: [C_in, C_out/g, k…]). Every output element meets a [C_in/g, k…] slice, every input element
    // of a transposed one a [C_out/g, k…] slice; the output's size is known at the end callback.
    const auto w = sizes(in[1]);
    double slice = 2.0;
    for (size_t d = 1; d < w.size(); ++d) slice *= static_cast<double>(w[d]);
    if (in[6].isBool() && in[6].toBool()) ctx->flops = slice * static_cast<double>(in[0].toTensor().numel());
    else ctx->flops_per_output = slice;
  } else if (std::strncmp(fn.name(), kKernelOpPrefix, std::strlen(kKernelOpPrefix)) == 0 && !in.empty() &&
             in.back().isDouble()) {
    ctx->flops = in.back().toDouble();
  } else {
    return ctx;
  }
  ctx->counted = true;
  for (const auto& v : in) ctx->input_bytes += nbytes(v);
  s.counted_depth += 1;
  return ctx;
}

void on_end(const at::RecordFunction& fn, at::ObserverContext* raw) {
  CensusState& s = t_state;
  auto* ctx = static_cast<OpStart*>(raw);
  if (!s.census || !ctx) return;
  if (ctx->user_scope) {
    s.scopes.pop_back();
    return;
  }
  s.depth -= 1;
  if (!ctx->counted) return;
  s.counted_depth -= 1;
  double out_bytes = 0, out_elements = 0;
  for (const auto& v : fn.outputs()) {
    out_bytes += nbytes(v);
    if (v.isTensor() && v.toTensor().defined()) out_elements += static_cast<double>(v.toTensor().numel());
  }
  const double flops = ctx->flops + ctx->flops_per_output * out_elements;
  OpTally& where = s.census->scopes[s.scopes.empty() ? std::string() : s.scopes.back()];
  where.flops += flops;
  where.bytes += ctx->input_bytes + out_bytes;
}

}  // namespace

OpCensus take_op_census(const std::function<void()>& fn) {
  OpCensus census;
  CensusState saved = t_state;
  t_state = CensusState{};
  t_state.census = &census;
  const auto handle = at::addThreadLocalCallback(at::RecordFunctionCallback(on_start, on_end)
                                                     .scopes({at::RecordScope::FUNCTION, at::RecordScope::USER_SCOPE})
                                                     .needsInputs(true)
                                                     .needsOutputs(true));
  try {
    fn();
  } catch (...) {
    at::removeCallback(handle);
    t_state = saved;
    throw;
  }
  at::removeCallback(handle);
  t_state = saved;
  for (const auto& [name, tally] : census.scopes) census.total += tally;
  return census;
}

double count_flops(const std::function<void()>& fn) { return take_op_census(fn).total.flops; }

}  // namespace mvam::core
