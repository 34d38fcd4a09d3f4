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

namespace mvam::nn {

namespace {

constexpr int64_t kMaxHeadDim = 128;
constexpr const char* kOpName = "mvam::fused_attention";  // core::kKernelOpPrefix + its own name
constexpr float kNegInf = -std::numeric_limits<float>::infinity();

// Eight floats in one vector (GCC/Clang vector extensions): one AVX register where the AVX2 clone runs, two SSE
// registers elsewhere; the same code serves both.
using V8 = float __attribute__((vector_size(32)));
using V8i = int32_t __attribute__((vector_size(32)));

#define MVAM_INLINE inline __attribute__((always_inline))

MVAM_INLINE V8 load8(const float* p) {
  V8 r;
  std::memcpy(&r, p, sizeof r);
  return r;
}

MVAM_INLINE void store8(float* p, V8 x) { std::memcpy(p, &x, sizeof x); }

MVAM_INLINE float sum8(V8 x) { return ((x[0] + x[4]) + (x[1] + x[5])) + ((x[2] + x[6]) + (x[3] + x[7])); }

// e^x for x ≤ 0 (scores less their maximum): Cephes' expf (range reduction by ln 2, degree-6 polynomial, within
// 2 ulp), exactly 0 below −87 and for −inf, as the softmax's masked keys need.
MVAM_INLINE V8 exp8(V8 x) {
  const V8i keep = x >= -87.0f;
  x = x < -87.0f ? V8{} - 87.0f : x;
  const V8 fx = x * 1.44269504088896341f + 0.5f;
  V8 n = __builtin_convertvector(__builtin_convertvector(fx, V8i), V8);
  n = n > fx ? n - 1.0f : n;  // floor (the conversion truncates towards 0)
  x = x - n * 0.693359375f + n * 2.12194440e-4f;
  V8 y = 1.9875691500e-4f * x + 1.3981999507e-3f;
  y = y * x + 8.3334519073e-3f;
  y = y * x + 4.1665795894e-2f;
  y = y * x + 1.6666665459e-1f;
  y = y * x + 5.0000001201e-1f;
  y = y * x * x + x + 1.0f;
  const V8i pow2_bits = (__builtin_convertvector(n, V8i) + 127) << 23;
  V8 pow2;
  std::memcpy(&pow2, &pow2_bits, sizeof pow2);
  y = y * pow2;
  V8i bits;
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
  const float* bias;           // [M8]: the additive mask, −inf past M
  float* scores;               // [M8] scratch
  float scale;
};

// V = dh / 8 vectors per row.
template <int V>
MVAM_INLINE void attend_rows(const HeadTask& t) {
  const int64_t M8 = (t.M + 7) / 8 * 8;
  float* s = t.scores;
  for (int64_t i = 0; i < t.N; ++i) {
    V8 q[V];
    for (int d = 0; d < V; ++d) q[d] = load8(t.q + i * t.q_row + 8 * d);
    // Scores, scaled after the dot product as the reference scales its product.
    float max = kNegInf;
    for (int64_t j = 0; j < t.M; ++j) {
      const float* k = t.keys[j];
      V8 acc = q[0] * load8(k);
      for (int d = 1; d < V; ++d) acc += q[d] * load8(k + 8 * d);
      const float score = sum8(acc) * t.scale + t.bias[j];
      s[j] = score;
      max = score > max ? score : max;
    }
    float* o = t.out + i * t.out_row;
    V8 acc[V];
    for (int d = 0; d < V; ++d) acc[d] = V8{};
    if (max != kNegInf) {
      // Softmax weights, eight keys per exponential; the padding past M is −inf and weighs 0.
      for (int64_t j = t.M; j < M8; ++j) s[j] = kNegInf;
      V8 total = V8{};
      for (int64_t j = 0; j < M8; j += 8) {
        const V8 e = exp8(load8(s + j) - max);
        store8(s + j, e);
        total += e;
      }
      const float inv = 1.0f / sum8(total);
      for (int64_t j = 0; j < t.M; ++j) {
        const float p = s[j] * inv;
        const float* v = t.values[j];
        for (int d = 0; d < V; ++d) acc[d] += p * load8(v + 8 * d);
      }
    }  // else every key is masked: the row is zeros, as in the reference
    for (int d = 0; d < V; ++d) store8(o + 8 * d, acc[d]);
  }
}

// attend_rows<v> for the row width v (1 … 16 vectors) of this task.
template <int... Vs>
MVAM_INLINE void attend_rows_of_width(int v, const HeadTask& t, std::integer_sequence<int, Vs...>) {
  (void)((v == Vs + 1 ? (attend_rows<Vs + 1>(t), true) : false) || ...);
}

using WidthSequence = std::make_integer_sequence<int, kMaxHeadDim / 8>;

void attend_portable(int v, const HeadTask& t) { attend_rows_of_width(v, t, WidthSequence{}); }

#if defined(__x86_64__) || defined(__i386__)
// The same code compiled for AVX2 and FMA, taken where the CPU has them (every x86-64 CPU since 2013–2015).
__attribute__((target("avx2,fma"))) void attend_avx2(int v, const HeadTask& t) {
  attend_rows_of_width(v, t, WidthSequence{});
}

bool cpu_has_avx2() {
  static const bool has = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return has;
}
#endif

void attend(int v, const HeadTask& t) {
#if defined(__x86_64__) || defined(__i386__)
  if (cpu_has_avx2()) return attend_avx2(v, t);
#endif
  attend_portable(v, t);
}

// A block's mask as one float bias row per batch row: [B, M], or undefined.
at::Tensor bias_rows(const at::Tensor& mask, int64_t B, int64_t M, size_t index) {
  if (!mask.defined()) return {};
  if (mask.numel() != B * M)
    throw Error("fused attention: block " + std::to_string(index) + " mask has " + std::to_string(mask.numel()) +
                " elements, expected B × M = " + std::to_string(B * M) + " ([B, M] or [B, 1, 1, M])");
  if (mask.scalar_type() == torch::kBool)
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

at::Tensor fused_attention(const at::Tensor& q, const std::vector<KeyBlock>& blocks) {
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
  const int64_t M8 = (M + 7) / 8 * 8;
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
  const int v = static_cast<int>(dh / 8);
  float* out_data = out.data_ptr<float>();
  const float* q_data = q.data_ptr<float>();

  // Heads in parallel when there is enough work for a second thread (a chunk of ≥ 16k multiply-adds).
  const int64_t grain = std::max<int64_t>(1, 16384 / std::max<int64_t>(1, N * M * dh));
  at::parallel_for(0, B * H, grain, [&](int64_t begin, int64_t end) {
    std::vector<const float*> keys(static_cast<size_t>(M)), values(static_cast<size_t>(M));
    std::vector<float> bias(static_cast<size_t>(M8), kNegInf), scores(static_cast<size_t>(M8));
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
      attend(v, task);
    }
  });
  at::Tensor result = out.permute({0, 2, 1, 3});
  if (record.isActive() && record.needsOutputs()) record.setOutputs(std::vector<c10::IValue>{result});
  return result;
}

}  // namespace mvam::nn
