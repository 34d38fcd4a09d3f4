#pragma once
// Vectors of 8 and 16 floats for memoryvam's own CPU kernels (fused_attention.cpp, packed_linear.cpp), in GCC /
// Clang vector extensions: the same source compiles to AVX-512, AVX2 or SSE code inside a function carrying the
// matching target attribute, and every helper here is always inlined into such a function.
#include <cstdint>
#include <cstring>

// Passing 32- and 64-byte vectors to these helpers would change the ABI where the instruction set is off, which
// GCC and Clang warn about; they are always inlined, so no call with that ABI exists.
#pragma GCC diagnostic ignored "-Wpsabi"

namespace mvam::nn::simd {

using F4 = float __attribute__((vector_size(16)));
using F8 = float __attribute__((vector_size(32)));
using I8 = int32_t __attribute__((vector_size(32)));
using F16 = float __attribute__((vector_size(64)));
using I16 = int32_t __attribute__((vector_size(64)));

#define MVAM_SIMD_INLINE inline __attribute__((always_inline))

template <class Vec>
MVAM_SIMD_INLINE Vec load(const float* p) {
  Vec r;
  std::memcpy(&r, p, sizeof r);
  return r;
}

template <class Vec>
MVAM_SIMD_INLINE void store(float* p, Vec x) {
  std::memcpy(p, &x, sizeof x);
}

// The lanes' sum by halving (lane i + lane i + L/2, …), the same order on every call and in every variant.
// __builtin_shufflevector needs Clang or GCC ≥ 12; older GCCs sum through memory in the same order.
#if defined(__clang__) || (defined(__GNUC__) && __GNUC__ >= 12)
MVAM_SIMD_INLINE float sum(F8 x) {
  const F4 a = __builtin_shufflevector(x, x, 0, 1, 2, 3) + __builtin_shufflevector(x, x, 4, 5, 6, 7);
  return (a[0] + a[2]) + (a[1] + a[3]);
}

MVAM_SIMD_INLINE float sum(F16 x) {
  return sum(F8(__builtin_shufflevector(x, x, 0, 1, 2, 3, 4, 5, 6, 7) +
                __builtin_shufflevector(x, x, 8, 9, 10, 11, 12, 13, 14, 15)));
}
#else
template <class Vec>
MVAM_SIMD_INLINE float sum(Vec x) {
  constexpr int L = sizeof(Vec) / sizeof(float);
  float a[L];
  std::memcpy(a, &x, sizeof a);
  for (int w = L / 2; w >= 1; w /= 2)
    for (int i = 0; i < w; ++i) a[i] += a[i + w];
  return a[0];
}
#endif

}  // namespace mvam::nn::simd
