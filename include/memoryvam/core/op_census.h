#pragma once
// What a piece of work asks of the machine, counted from the libtorch operators it calls on this thread: how many
// operators the code called (each costs dispatch overhead, whatever its size), the FLOPs of its matrix products and
// convolutions, and the bytes of their operands. Counted by a RecordFunction callback that lives only while the
// work runs, so code without a census pays nothing. Split by the innermost RecordFunction user scope open at each
// operator (RECORD_USER_SCOPE), which is how a benchmark attributes the counts to its stages.
//
//   const mvam::core::OpCensus c = mvam::core::take_op_census([&] { policy.infer(obs, instruction); });
//   c.total.flops;  c.scopes.at(mvam::policy::kScopeBackbone).ops;
//
// FLOPs: 2 per multiply-add of aten::mm / addmm / bmm / baddbmm / mv / addmv / dot and of aten::convolution (every
// conv1d/2d/3d and transposed convolution goes through it), from their shapes; an operator inside one already
// counted (a convolution's own matrix products) is not counted again. memoryvam's own kernels (nn/fused_attention.h)
// record themselves as operators named "mvam::…" whose last input is their FLOP count, and are counted with it. Elementwise work, norms and softmax are not
// FLOPs here: they are counted as operators. Bytes: the counted operators' tensor inputs read and output written,
// once per call (a lower bound on memory traffic: it ignores caches missing and re-reading).
#include <cstdint>
#include <functional>
#include <map>
#include <string>

namespace mvam::core {

/// The name prefix of memoryvam's own kernels as operators: RECORD them with their tensor operands followed by
/// their FLOPs as a double, and a census counts them as it counts a matrix product.
inline constexpr const char* kKernelOpPrefix = "mvam::";

struct OpTally {
  int64_t ops = 0;   ///< operators the code called (not the ones those call in turn)
  double flops = 0;  ///< of the matrix products and convolutions
  double bytes = 0;  ///< operand bytes of the matrix products and convolutions
  OpTally& operator+=(const OpTally& o);
};

struct OpCensus {
  OpTally total;
  /// By the innermost user scope open when the operator was called; "" = outside every user scope.
  std::map<std::string, OpTally> scopes;
  /// The scope's tally, zero when nothing ran in it.
  OpTally scope(const std::string& name) const;
};

/// Runs `fn` on this thread and counts the operators it calls. Rethrows what `fn` throws.
OpCensus take_op_census(const std::function<void()>& fn);

/// FLOPs of the matrix products and convolutions `fn` runs (take_op_census(fn).total.flops).
double count_flops(const std::function<void()>& fn);

}  // namespace mvam::core
