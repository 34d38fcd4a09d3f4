#include "memoryvam/nn/packed_linear.h"

#include <algorithm>
#include <cstring>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/system_info.h"
#include "nn/simd.h"

namespace mvam::nn {

namespace {

constexpr const char* kPackedLinearOpName = "mvam::packed_linear";  // core::kKernelOpPrefix + its own name
constexpr int kTileRows = 6;
constexpr int64_t kBlockRows = 8 * kTileRows;  // rows of one unit of parallel work

// ---- the packed layout ----
//
// A panel is P = Layout::panel consecutive output features; the last one is as many vectors as its features need.
// Panel p holds, for every input k in order, its features' weights: packed[p·P·K + k·width + j] = W[p·P + j, k],
// zero past N. A tile then reads one contiguous line of the panel per input.
struct Layout {
  int lanes = 0;  // floats per vector: 16 (AVX-512) or 8 (AVX2)
  int panel = 0;  // features per full panel: 4 vectors on AVX-512, 2 on AVX2
};

int64_t panel_width(const Layout& l, int64_t n0, int64_t N) {
  const int64_t cols = std::min<int64_t>(l.panel, N - n0);
  return (cols + l.lanes - 1) / l.lanes * l.lanes;
}

// The layout for a matrix W' [N', K'] held as its transpose T [K', N'] (rows ldt apart): each panel line is a piece
// of one row of T. A weight packs this way from its transpose, and the backward pass packs Wᵀ from W and Xᵀ from the
// layer's input X.
at::Tensor pack_transposed(const float* t, int64_t k_inputs, int64_t n_features, int64_t ldt, const Layout& l) {
  int64_t total = 0;
  for (int64_t n0 = 0; n0 < n_features; n0 += l.panel) total += panel_width(l, n0, n_features) * k_inputs;
  at::Tensor packed = torch::zeros({total}, torch::kFloat);
  float* out = packed.data_ptr<float>();
  for (int64_t n0 = 0; n0 < n_features; n0 += l.panel) {
    const int64_t width = panel_width(l, n0, n_features), cols = std::min<int64_t>(l.panel, n_features - n0);
    float* dst = out + n0 * k_inputs;
    for (int64_t k = 0; k < k_inputs; ++k)
      std::memcpy(dst + k * width, t + k * ldt + n0, static_cast<size_t>(cols) * sizeof(float));
  }
  return packed;
}

// A weight W [N, K] packed: from its transpose, so that every panel line is one contiguous copy.
at::Tensor pack(const at::Tensor& weight, const Layout& l) {
  const at::Tensor t = weight.t().contiguous();  // [K, N]
  return pack_transposed(t.data_ptr<float>(), weight.size(1), weight.size(0), weight.size(0), l);
}

// ---- the cache of packed weights ----
//
// Keyed by the weight's TensorImpl. The weak reference keeps that address from being reused while the entry lives
// (an intrusive_ptr's object is freed only when its weak count drops too), so a key that matches is the same
// tensor; its version counter and data pointer say whether it still holds the values that were packed.
struct Entry {
  c10::weak_intrusive_ptr<c10::TensorImpl, c10::UndefinedTensorImpl> owner;
  int64_t version;
  const void* data;
  int panel;
  at::Tensor packed;
};

struct Cache {
  std::mutex mutex;
  std::unordered_map<const c10::TensorImpl*, Entry> entries;
};

Cache& cache() {
  static Cache* c = new Cache;  // never destroyed: kernels may run during static destruction
  return *c;
}

at::Tensor packed_weight(const at::Tensor& weight, const Layout& l) {
  Cache& c = cache();
  const std::lock_guard<std::mutex> lock(c.mutex);
  const c10::TensorImpl* key = weight.unsafeGetTensorImpl();
  auto it = c.entries.find(key);
  if (it != c.entries.end() && it->second.version == weight._version() && it->second.data == weight.data_ptr() &&
      it->second.panel == l.panel)
    return it->second.packed;
  // Weights freed since the last miss give their copies back.
  for (auto e = c.entries.begin(); e != c.entries.end();) e = e->second.owner.expired() ? c.entries.erase(e) : ++e;
  Entry entry{c10::weak_intrusive_ptr<c10::TensorImpl, c10::UndefinedTensorImpl>(weight.getIntrusivePtr()),
              static_cast<int64_t>(weight._version()), weight.data_ptr(), l.panel, pack(weight, l)};
  at::Tensor packed = entry.packed;
  c.entries.insert_or_assign(key, std::move(entry));
  return packed;
}

// ---- the kernel ----

struct Problem {
  const float* x;       // [M, K], rows ldx apart
  int64_t ldx;
  const float* packed;  // pack()'s layout
  const float* bias;    // [N] or null
  float* y;             // [M, N], contiguous
  int64_t M, N, K;
};

// y[r, 0:cols] = bias + x[r] · panel for R rows: R × J vectors of accumulators stay in registers while the panel's
// lines stream through once; every input is broadcast against the J vectors of its line.
template <class Vec, int R, int J>
MVAM_SIMD_INLINE void tile(const float* x, int64_t ldx, const float* panel, int64_t K, const float* bias, float* y,
                           int64_t ldy, int64_t cols) {
  constexpr int L = sizeof(Vec) / sizeof(float), W = J * L;
  Vec acc[R][J];
  for (int j = 0; j < J; ++j) {
    const Vec b = bias ? simd::load<Vec>(bias + j * L) : Vec{};
    for (int r = 0; r < R; ++r) acc[r][j] = b;
  }
  for (int64_t k = 0; k < K; ++k) {
    Vec w[J];
    for (int j = 0; j < J; ++j) w[j] = simd::load<Vec>(panel + k * W + j * L);
    for (int r = 0; r < R; ++r) {
      const Vec a = Vec{} + x[r * ldx + k];
      for (int j = 0; j < J; ++j) acc[r][j] += a * w[j];
    }
  }
  if (cols == W) {
    for (int r = 0; r < R; ++r)
      for (int j = 0; j < J; ++j) simd::store(y + r * ldy + j * L, acc[r][j]);
    return;
  }
  // A last, partial panel: through a scratch tile, then the columns that exist.
  float out[R][W];
  for (int r = 0; r < R; ++r) {
    for (int j = 0; j < J; ++j) simd::store(&out[r][j * L], acc[r][j]);
    std::memcpy(y + r * ldy, out[r], static_cast<size_t>(cols) * sizeof(float));
  }
}

// Rows [m0, m1) against one panel of J vectors: tiles of six rows, then the 1–5 left.
template <class Vec, int J>
MVAM_SIMD_INLINE void panel_rows(const Problem& p, int64_t m0, int64_t m1, int64_t n0, int64_t cols) {
  const float* panel = p.packed + n0 * p.K;
  // A partial panel's bias, padded with zeros to its vectors.
  float padded_bias[J * sizeof(Vec) / sizeof(float)] = {};
  const float* bias = p.bias ? p.bias + n0 : nullptr;
  if (bias && cols < J * static_cast<int64_t>(sizeof(Vec) / sizeof(float))) {
    std::memcpy(padded_bias, bias, static_cast<size_t>(cols) * sizeof(float));
    bias = padded_bias;
  }
  const auto at = [&](int64_t m) { return std::make_pair(p.x + m * p.ldx, p.y + m * p.N + n0); };
  int64_t m = m0;
  for (; m + kTileRows <= m1; m += kTileRows) {
    const auto [x, y] = at(m);
    tile<Vec, kTileRows, J>(x, p.ldx, panel, p.K, bias, y, p.N, cols);
  }
  const auto [x, y] = at(m);
  switch (m1 - m) {
    case 5: tile<Vec, 5, J>(x, p.ldx, panel, p.K, bias, y, p.N, cols); break;
    case 4: tile<Vec, 4, J>(x, p.ldx, panel, p.K, bias, y, p.N, cols); break;
    case 3: tile<Vec, 3, J>(x, p.ldx, panel, p.K, bias, y, p.N, cols); break;
    case 2: tile<Vec, 2, J>(x, p.ldx, panel, p.K, bias, y, p.N, cols); break;
    case 1: tile<Vec, 1, J>(x, p.ldx, panel, p.K, bias, y, p.N, cols); break;
    default: break;
  }
}

// One unit of work: a block of rows against one panel, whose vectors the panel's width decides.
template <class Vec>
MVAM_SIMD_INLINE void unit(const Problem& p, const Layout& l, int64_t n0, int64_t m0, int64_t m1) {
  const int64_t cols = std::min<int64_t>(l.panel, p.N - n0);
  switch ((cols + l.lanes - 1) / l.lanes) {
    case 4: panel_rows<Vec, 4>(p, m0, m1, n0, cols); break;
    case 3: panel_rows<Vec, 3>(p, m0, m1, n0, cols); break;
    case 2: panel_rows<Vec, 2>(p, m0, m1, n0, cols); break;
    default: panel_rows<Vec, 1>(p, m0, m1, n0, cols); break;
  }
}

#if defined(__x86_64__)
__attribute__((target("avx512f"))) void unit_avx512(const Problem& p, const Layout& l, int64_t n0, int64_t m0,
                                                    int64_t m1) {
  unit<simd::F16>(p, l, n0, m0, m1);
}
__attribute__((target("avx2,fma"))) void unit_avx2(const Problem& p, const Layout& l, int64_t n0, int64_t m0,
                                                   int64_t m1) {
  unit<simd::F8>(p, l, n0, m0, m1);
}
#endif

bool has_avx512() {
#if defined(__x86_64__)
  static const bool has = __builtin_cpu_supports("avx512f");
  return has;
#else
  return false;
#endif
}

bool has_avx2() {
#if defined(__x86_64__)
  static const bool has = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return has;
#else
  return false;
#endif
}

// The widest variant the CPU runs at `limit`; lanes = 0 where none does.
Layout layout_for(SimdLimit limit) {
  if (limit == SimdLimit::kWidest && has_avx512()) return {16, 64};
  if (limit != SimdLimit::kPortable && has_avx2()) return {8, 16};  // 6 × 2 accumulators: AVX2 has 16 registers
  return {};
}

// y = x · packedᵀ (+ bias) over units of (panel, block of rows), in parallel when a chunk has ≥ 1 MFLOP: a second
// thread's start costs more than a smaller one.
void gemm(const Problem& p, const Layout& l) {
  const int64_t panels = (p.N + l.panel - 1) / l.panel, blocks = (p.M + kBlockRows - 1) / kBlockRows;
  const int64_t unit_flops = 2 * std::min(p.M, kBlockRows) * std::min<int64_t>(p.N, l.panel) * p.K;
  const int64_t grain = std::max<int64_t>(1, (int64_t{1} << 20) / std::max<int64_t>(1, unit_flops));
  at::parallel_for(0, panels * blocks, grain, [&](int64_t begin, int64_t end) {
    for (int64_t u = begin; u < end; ++u) {
      const int64_t n0 = (u / blocks) * l.panel, m0 = (u % blocks) * kBlockRows;
      const int64_t m1 = std::min(p.M, m0 + kBlockRows);
#if defined(__x86_64__)
      if (l.lanes == 16)
        unit_avx512(p, l, n0, m0, m1);
      else
        unit_avx2(p, l, n0, m0, m1);
#endif
    }
  });
}

bool cpu_float(const at::Tensor& t) {
  return t.device().is_cpu() && t.scalar_type() == torch::kFloat && t.layout() == torch::kStrided;
}

// ---- training: the same kernel forward and backward ----
//
// y = x Wᵀ + b forward; dX = dY W and dW = dYᵀ X are linears too, of packed Wᵀ and packed Xᵀ (both packed per call:
// an optimiser step changes W every step anyway), and db = Σ dY. With create_graph the backward runs libtorch's
// differentiable products instead, so a second derivative stays right.
class PackedLinearFunction : public torch::autograd::Function<PackedLinearFunction> {
 public:
  // `bias` is [N], or [0] for none: libtorch 1.13's apply() takes no undefined tensor.
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& x, const at::Tensor& weight,
                            const at::Tensor& bias) {
    ctx->save_for_backward({x, weight});
    ctx->saved_data["bias"] = bias.numel() > 0;
    return packed_linear(x, weight, bias.numel() > 0 ? bias : at::Tensor());  // runs without grad mode
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor& x = saved[0];
    const at::Tensor& weight = saved[1];
    const int64_t N = weight.size(0), K = weight.size(1);
    const at::Tensor dy = grads[0].reshape({-1, N}).contiguous();
    const at::Tensor rows = x.reshape({-1, K}).contiguous();
    const int64_t M = dy.size(0);
    at::Tensor dx, dw, db;
    if (at::GradMode::is_enabled()) {  // create_graph: a graph of differentiable products
      if (ctx->needs_input_grad(0)) dx = dy.matmul(weight).view(x.sizes());
      if (ctx->needs_input_grad(1)) dw = dy.t().matmul(rows);
    } else {
      const Layout l = layout_for(SimdLimit::kWidest);
      if (ctx->needs_input_grad(0) && M > 0) {
        dx = torch::empty({M, K}, x.options());
        const at::Tensor wt = pack_transposed(weight.data_ptr<float>(), N, K, K, l);  // Wᵀ [K, N], packed
        gemm({dy.data_ptr<float>(), N, wt.data_ptr<float>(), nullptr, dx.data_ptr<float>(), M, K, N}, l);
        dx = dx.view(x.sizes());
      } else if (ctx->needs_input_grad(0)) {
        dx = torch::zeros_like(x);
      }
      if (ctx->needs_input_grad(1)) {
        dw = torch::empty({N, K}, weight.options());
        if (M == 0) {
          dw.zero_();
        } else {
          const at::Tensor dyt = dy.t().contiguous();                                     // [N, M]
          const at::Tensor xt = pack_transposed(rows.data_ptr<float>(), M, K, K, l);        // Xᵀ [K, M], packed
          gemm({dyt.data_ptr<float>(), M, xt.data_ptr<float>(), nullptr, dw.data_ptr<float>(), N, K, M}, l);
        }
      }
    }
    if (ctx->saved_data["bias"].toBool() && ctx->needs_input_grad(2)) db = dy.sum(0);
    return {dx, dw, db};
  }
};

}  // namespace

bool packed_linear_supported(SimdLimit limit) { return layout_for(limit).lanes > 0; }

namespace {
// Everything packed_linear needs but the absence of a gradient to record.
bool kernel_takes(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias, SimdLimit limit) {
  if (!packed_linear_supported(limit) || !x.defined() || !weight.defined() || x.dim() < 1 || weight.dim() != 2)
    return false;
  if (!cpu_float(x) || !cpu_float(weight) || !weight.is_contiguous() || weight.is_inference() ||
      x.size(-1) != weight.size(1))
    return false;
  return !bias.defined() || cpu_float(bias);
}

bool records_grad(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias) {
  const bool wants = x.requires_grad() || weight.requires_grad() || (bias.defined() && bias.requires_grad());
  return wants && at::GradMode::is_enabled();
}
}  // namespace

bool packed_linear_applies(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias, SimdLimit limit) {
  return kernel_takes(x, weight, bias, limit) && !records_grad(x, weight, bias);
}

at::Tensor packed_linear(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias, SimdLimit limit) {
  if (!packed_linear_applies(x, weight, bias, limit))
    throw Error("packed_linear: needs an AVX-512 or AVX2 CPU, float32 CPU tensors x [..., K] and weight [N, K] "
                "contiguous (not an inference tensor), and no gradient to record (use the layer's forward otherwise)");
  const int64_t K = weight.size(1), N = weight.size(0);
  if (bias.defined() && (bias.numel() != N || !bias.is_contiguous()))
    throw Error("packed_linear: bias must be a contiguous float32 [N = " + std::to_string(N) + "], got " +
                std::to_string(bias.numel()) + " elements");
  int64_t M = 1;
  for (int64_t d = 0; d + 1 < x.dim(); ++d) M *= x.size(d);
  // An operator to a profiler or a census (core/op_census.h), with its FLOPs as the last input.
  at::RecordFunction record(at::RecordScope::FUNCTION);
  std::vector<c10::IValue> recorded;
  if (record.isActive()) {
    if (record.needsInputs()) recorded = {x, weight, 2.0 * static_cast<double>(M * K * N)};
    record.before(kPackedLinearOpName, &recorded);
  }
  std::vector<int64_t> out_sizes = x.sizes().vec();
  out_sizes.back() = N;
  at::Tensor y = torch::empty(out_sizes, x.options());
  if (M > 0 && N > 0 && K == 0) y.copy_(bias.defined() ? bias.expand_as(y) : torch::zeros_like(y));
  if (M > 0 && N > 0 && K > 0) {
    at::Tensor rows = x.reshape({M, K});
    if (rows.stride(1) != 1) rows = rows.contiguous();
    const Layout l = layout_for(limit);
    const at::Tensor packed = packed_weight(weight, l);
    gemm({rows.data_ptr<float>(), rows.stride(0), packed.data_ptr<float>(),
          bias.defined() ? bias.data_ptr<float>() : nullptr, y.data_ptr<float>(), M, N, K},
         l);
  }
  if (record.isActive() && record.needsOutputs()) record.setOutputs(std::vector<c10::IValue>{y});
  return y;
}

bool packed_linear_trains(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias) {
  return records_grad(x, weight, bias) && core::blas_threads() == 1 &&
         kernel_takes(x, weight, bias, SimdLimit::kWidest);
}

at::Tensor linear(const torch::nn::Linear& layer, const at::Tensor& x) {
  if (packed_linear_applies(x, layer->weight, layer->bias)) return packed_linear(x, layer->weight, layer->bias);
  if (packed_linear_trains(x, layer->weight, layer->bias))
    return PackedLinearFunction::apply(x, layer->weight,
                                       layer->bias.defined() ? layer->bias : torch::empty({0}, x.options()));
  return layer.ptr()->forward(x);
}

PackedWeightCacheStats packed_weight_cache_stats() {
  Cache& c = cache();
  const std::lock_guard<std::mutex> lock(c.mutex);
  PackedWeightCacheStats s;
  for (const auto& [key, e] : c.entries) {
    if (e.owner.expired()) continue;
    s.weights += 1;
    s.bytes += e.packed.numel() * static_cast<int64_t>(sizeof(float));
  }
  return s;
}

void clear_packed_weight_cache() {
  Cache& c = cache();
  const std::lock_guard<std::mutex> lock(c.mutex);
  c.entries.clear();
}

core::MatmulPeak measure_best_matmul_peak(const c10::Device& device) {
  const int64_t n = core::matmul_peak_size(device);
  core::MatmulPeak best = core::measure_matmul_peak(n, 10, device);
  if (!device.is_cpu() || !packed_linear_supported()) return best;
  torch::NoGradGuard no_grad;
  const at::Tensor x = torch::randn({n, n}), w = torch::randn({n, n});
  const core::MatmulPeak kernel = core::measure_matmul_rate(n, 10, [&] { packed_linear(x, w, {}); }, device);
  return kernel.gflops > best.gflops ? kernel : best;
}

}  // namespace mvam::nn
