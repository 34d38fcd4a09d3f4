#include "memoryvam/nn/fused_attention.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "nn/simd.h"

namespace mvam::nn {

namespace {

constexpr int64_t kMaxHeadDim = 128;
constexpr const char* kOpName = "mvam::fused_attention";  // core::kKernelOpPrefix + its own name
constexpr float kNegInf = -std::numeric_limits<float>::infinity();

// The same code is compiled three times: for AVX-512 (sixteen lanes, one register), for AVX2 + FMA (eight lanes,
// one register) and portably (eight lanes in two SSE registers); attend() takes the widest the CPU has.
using simd::F16;
using simd::F8;
using simd::load;
using simd::store;
using simd::sum;

template <class Vec> struct VecTraits;
template <> struct VecTraits<F8> {
  static constexpr int lanes = 8;
  using Int = simd::I8;
};
template <> struct VecTraits<F16> {
  static constexpr int lanes = 16;
  using Int = simd::I16;
};

// Query rows that share one pass over the keys and values, so that each key row and value row is loaded once for
// all of them (the paper's Recap reads 2.5 MB of keys and values per layer and step), and output vectors per row
// accumulated at once: 4 × 2 accumulators fit AVX2's 16 registers. On AVX-512, 8 or 16 rows were slower at the
// Recap's shape (383 and 380 against 323 µs per call, 2026-12-22).
constexpr int kRowsPerPass = 4;
constexpr int kChunk = 2;

// Scores are padded to a multiple of the widest vector, so every variant's exponential pass reads whole vectors.
constexpr int64_t kScorePad = 16;

// e^x for x ≤ 0 (scores less their maximum): Cephes' expf (range reduction by ln 2, degree-6 polynomial, within
// 2 ulp), exactly 0 below −87 and for −inf, as the softmax's masked keys need.
template <class Vec>
MVAM_SIMD_INLINE Vec exp_nonpositive(Vec x) {
  using Int = typename VecTraits<Vec>::Int;
  const Int keep = x >= -87.0f;
  x = x < -87.0f ? Vec{} - 87.0f : x;
  const Vec fx = x * 1.44269504088896341f + 0.5f;
  Vec n = __builtin_convertvector(__builtin_convertvector(fx, Int), Vec);
  n = n > fx ? n - 1.0f : n;  // floor (the conversion truncates towards 0)
  x = x - n * 0.693359375f + n * 2.12194440e-4f;
  Vec y = 1.9875691500e-4f * x + 1.3981999507e-3f;
  y = y * x + 8.3334519073e-3f;
  y = y * x + 4.1665795894e-2f;
  y = y * x + 1.6666665459e-1f;
  y = y * x + 5.0000001201e-1f;
  y = y * x * x + x + 1.0f;
  const Int pow2_bits = (__builtin_convertvector(n, Int) + 127) << 23;
  Vec pow2;
  std::memcpy(&pow2, &pow2_bits, sizeof pow2);
  y = y * pow2;
  Int bits;
  std::memcpy(&bits, &y, sizeof bits);
  bits &= keep;
  std::memcpy(&y, &bits, sizeof y);
  return y;
}

// One head of one batch row: its N query rows against M keys given by pointer (the blocks' rows, in order).
struct HeadTask {
  const float* q;      // row i at q + i * q_row
  int64_t q_row;
  float* out;          // row i at out + i * out_row
  int64_t out_row;
  int64_t N, M;
  const float* const* keys;    // [M] rows of dh floats
  const float* const* values;  // [M]
  const float* bias;           // [M padded to kScorePad]: the additive mask, −inf past M
  float* scores;               // [kRowsPerPass, M padded] scratch
  float scale;
};

// Rows i0 … i0 + R − 1 of a head whose rows are V vectors wide. Every output element sums its keys in key order,
// whatever R is, so the result does not depend on how rows are grouped.
template <class Vec, int V, int R>
MVAM_SIMD_INLINE void attend_row_group(const HeadTask& t, int64_t i0) {
  constexpr int L = VecTraits<Vec>::lanes;
  const int64_t padded = (t.M + kScorePad - 1) / kScorePad * kScorePad;
  const float* q[R];
  float* s[R];
  float max[R];
  for (int r = 0; r < R; ++r) {
    q[r] = t.q + (i0 + r) * t.q_row;
    s[r] = t.scores + r * padded;
    max[r] = kNegInf;
  }
  // Scores, scaled after the dot product as the reference scales its product.
  for (int64_t j = 0; j < t.M; ++j) {
    const float* k = t.keys[j];
    // The key rows stream from memory once they outgrow the caches; ask for the one 8 ahead.
    if (j + 8 < t.M)
      for (int d = 0; d < V * L; d += 16) __builtin_prefetch(t.keys[j + 8] + d);
    Vec acc[R];
    const Vec k0 = load<Vec>(k);
    for (int r = 0; r < R; ++r) acc[r] = load<Vec>(q[r]) * k0;
    for (int d = 1; d < V; ++d) {
      const Vec kd = load<Vec>(k + L * d);
      for (int r = 0; r < R; ++r) acc[r] += load<Vec>(q[r] + L * d) * kd;
    }
    for (int r = 0; r < R; ++r) {
      const float score = sum(acc[r]) * t.scale + t.bias[j];
      s[r][j] = score;
      max[r] = score > max[r] ? score : max[r];
    }
  }
  // Softmax weights, one exponential per vector of keys; the padding past M is −inf and weighs 0. A row whose
  // keys are all masked weighs every key 0, so its output is zeros, as in the reference.
  for (int r = 0; r < R; ++r) {
    for (int64_t j = t.M; j < padded; ++j) s[r][j] = kNegInf;
    if (max[r] == kNegInf) {
      for (int64_t j = 0; j < padded; ++j) s[r][j] = 0.0f;
      continue;
    }
    Vec total = Vec{};
    for (int64_t j = 0; j < padded; j += L) {
      const Vec e = exp_nonpositive(load<Vec>(s[r] + j) - max[r]);
      store(s[r] + j, e);
      total += e;
    }
    const float inv = 1.0f / sum(total);
    for (int64_t j = 0; j < padded; j += L) store(s[r] + j, load<Vec>(s[r] + j) * inv);
  }
  // Output rows, kChunk vectors of dh at a time, each value row's slice loaded once for all R rows.
  constexpr int C = kChunk;
  for (int c = 0; c < V; c += C) {
    const int width = c + C <= V ? C : V - c;
    Vec acc[R][C];
    for (int r = 0; r < R; ++r)
      for (int u = 0; u < C; ++u) acc[r][u] = Vec{};
    for (int64_t j = 0; j < t.M; ++j) {
      const float* v = t.values[j] + L * c;
      if (j + 8 < t.M) __builtin_prefetch(t.values[j + 8] + L * c);
      Vec vu[C];
      for (int u = 0; u < C; ++u) vu[u] = u < width ? load<Vec>(v + L * u) : Vec{};
      for (int r = 0; r < R; ++r)
        for (int u = 0; u < C; ++u) acc[r][u] += s[r][j] * vu[u];
    }
    for (int r = 0; r < R; ++r)
      for (int u = 0; u < width; ++u) store(t.out + (i0 + r) * t.out_row + L * (c + u), acc[r][u]);
  }
}

template <class Vec, int V>
MVAM_SIMD_INLINE void attend_rows(const HeadTask& t) {
  int64_t i = 0;
  for (; i + kRowsPerPass <= t.N; i += kRowsPerPass) attend_row_group<Vec, V, kRowsPerPass>(t, i);
  for (; i < t.N; ++i) attend_row_group<Vec, V, 1>(t, i);
}

// attend_rows<Vec, v> for the row width v (1 … kMaxHeadDim / lanes vectors) of this task.
template <class Vec, int... Vs>
MVAM_SIMD_INLINE void attend_rows_of_width(int v, const HeadTask& t, std::integer_sequence<int, Vs...>) {
  (void)((v == Vs + 1 ? (attend_rows<Vec, Vs + 1>(t), true) : false) || ...);
}

template <class Vec>
MVAM_SIMD_INLINE void attend_with(int64_t dh, const HeadTask& t) {
  constexpr int L = VecTraits<Vec>::lanes;
  attend_rows_of_width<Vec>(static_cast<int>(dh / L), t, std::make_integer_sequence<int, kMaxHeadDim / L>{});
}

void attend_portable(int64_t dh, const HeadTask& t) { attend_with<F8>(dh, t); }

#if defined(__x86_64__)
__attribute__((target("avx2,fma"))) void attend_avx2(int64_t dh, const HeadTask& t) { attend_with<F8>(dh, t); }
__attribute__((target("avx512f"))) void attend_avx512(int64_t dh, const HeadTask& t) { attend_with<F16>(dh, t); }
#endif

// The widest variant this CPU runs for rows of dh floats (AVX-512 needs dh to be a multiple of 16), at most `limit`.
void attend(int64_t dh, const HeadTask& t, SimdLimit limit) {
#if defined(__x86_64__)
  static const bool avx512 = __builtin_cpu_supports("avx512f");
  static const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  if (limit == SimdLimit::kWidest && avx512 && dh % 16 == 0) return attend_avx512(dh, t);
  if (limit != SimdLimit::kPortable && avx2) return attend_avx2(dh, t);
#endif
  attend_portable(dh, t);
}

// A block's mask as one float bias row per batch row: [B, M], or undefined.
at::Tensor bias_rows(const at::Tensor& mask, int64_t B, int64_t M, size_t index) {
  if (!mask.defined()) return {};
  if (mask.numel() != B * M)
    throw Error("fused attention: block " + std::to_string(index) + " mask has " + std::to_string(mask.numel()) +
                " elements, expected B × M = " + std::to_string(B * M) + " ([B, M] or [B, 1, 1, M])");
  if (!at::isFloatingType(mask.scalar_type()))  // bool or 0/1: true = attend
    return torch::zeros({B, M}, torch::kFloat).masked_fill_(mask.reshape({B, M}).logical_not(), kNegInf);
  return mask.reshape({B, M}).to(torch::kFloat).contiguous();
}

}  // namespace

bool fused_attention_applies(const at::Tensor& q, const std::vector<KeyBlock>& blocks) {
  const auto fits = [](const at::Tensor& t) {
    return t.defined() && t.dim() == 4 && t.device().is_cpu() && t.scalar_type() == torch::kFloat &&
           t.layout() == torch::kStrided && t.stride(3) == 1;
  };
  if (!fits(q) || blocks.empty() || q.size(3) % 8 != 0 || q.size(3) > kMaxHeadDim) return false;
  bool wants_grad = q.requires_grad();
  for (const KeyBlock& b : blocks) {
    if (!fits(b.k) || !fits(b.v) || (b.mask.defined() && !b.mask.device().is_cpu())) return false;
    wants_grad = wants_grad || b.k.requires_grad() || b.v.requires_grad();
  }
  return !(wants_grad && at::GradMode::is_enabled());
}

at::Tensor fused_attention(const at::Tensor& q, const std::vector<KeyBlock>& blocks, SimdLimit limit) {
  if (!fused_attention_applies(q, blocks))
    throw Error("fused attention: needs float32 CPU tensors [B, H, N, dh] with dh a multiple of 8 up to " +
                std::to_string(kMaxHeadDim) + ", unit stride along dh, and no gradient to record "
                "(use nn::reference_attention otherwise)");
  const int64_t B = q.size(0), H = q.size(1), N = q.size(2), dh = q.size(3);
  int64_t M = 0;
  std::vector<at::Tensor> biases;
  for (size_t i = 0; i < blocks.size(); ++i) {
    const std::string name = "fused attention block " + std::to_string(i);
    check_shape(blocks[i].k, {B, H, -1, dh}, name + " keys");
    check_shape(blocks[i].v, {B, H, blocks[i].k.size(2), dh}, name + " values");
    biases.push_back(bias_rows(blocks[i].mask, B, blocks[i].k.size(2), i));
    M += blocks[i].k.size(2);
  }
  const int64_t padded = (M + kScorePad - 1) / kScorePad * kScorePad;
  // An operator to a profiler or a census (core/op_census.h), with its two products' FLOPs as the last input.
  at::RecordFunction record(at::RecordScope::FUNCTION);
  std::vector<c10::IValue> recorded;
  if (record.isActive()) {
    if (record.needsInputs()) {
      recorded.emplace_back(q);
      for (const KeyBlock& b : blocks) {
        recorded.emplace_back(b.k);
        recorded.emplace_back(b.v);
      }
      recorded.emplace_back(4.0 * static_cast<double>(B * H * N * M * dh));
    }
    record.before(kOpName, &recorded);
  }
  at::Tensor out = torch::empty({B, N, H, dh}, q.options());
  const float scale = static_cast<float>(1.0 / std::sqrt(static_cast<double>(dh)));
  float* out_data = out.data_ptr<float>();
  const float* q_data = q.data_ptr<float>();

  // Heads in parallel when there is enough work for a second thread (a chunk of ≥ 16k multiply-adds).
  const int64_t grain = std::max<int64_t>(1, 16384 / std::max<int64_t>(1, N * M * dh));
  at::parallel_for(0, B * H, grain, [&](int64_t begin, int64_t end) {
    std::vector<const float*> keys(static_cast<size_t>(M)), values(static_cast<size_t>(M));
    std::vector<float> bias(static_cast<size_t>(padded), kNegInf), scores(static_cast<size_t>(kRowsPerPass * padded));
    for (int64_t g = begin; g < end; ++g) {
      const int64_t b = g / H, h = g % H;
      int64_t j = 0;
      for (size_t i = 0; i < blocks.size(); ++i) {
        const at::Tensor& k = blocks[i].k;
        const at::Tensor& val = blocks[i].v;
        const float* kb = k.data_ptr<float>() + b * k.stride(0) + h * k.stride(1);
        const float* vb = val.data_ptr<float>() + b * val.stride(0) + h * val.stride(1);
        const float* mb = biases[i].defined() ? biases[i].data_ptr<float>() + b * k.size(2) : nullptr;
        for (int64_t m = 0; m < k.size(2); ++m, ++j) {
          keys[j] = kb + m * k.stride(2);
          values[j] = vb + m * val.stride(2);
          bias[j] = mb ? mb[m] : 0.0f;
        }
      }
      const HeadTask task{q_data + b * q.stride(0) + h * q.stride(1), q.stride(2), out_data + (b * N * H + h) * dh,
                          H * dh, N, M, keys.data(), values.data(), bias.data(), scores.data(), scale};
      attend(dh, task, limit);
    }
  });
  at::Tensor result = out.permute({0, 2, 1, 3});
  if (record.isActive() && record.needsOutputs()) record.setOutputs(std::vector<c10::IValue>{result});
  return result;
}

}  // namespace mvam::nn
