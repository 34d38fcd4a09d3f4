#pragma once
// Which instruction sets memoryvam's own CPU kernels (fused_attention, packed_linear) may use.

namespace mvam::nn {

/// The widest instruction set a kernel may use: the CPU's widest by default; the narrower ones are what other CPUs
/// run, so tests can check them here too.
enum class SimdLimit { kWidest, kAvx2, kPortable };

}  // namespace mvam::nn
