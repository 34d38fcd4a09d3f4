// memoryvam's own inference kernels against the libtorch paths they replace, at the shapes the runtime calls them
// with (bench/README.md, "Inference speed (#20): the fused attention and the few-row linear"):
//   - nn::few_row_linear against torch's linear: the paper Recap's 16 latents and one new frame, the small action
//     decoders' 8 action tokens;
//   - nn::fused_attention against nn::reference_attention: the small UNet's temporal (8 frames) and spatial
//     (16 tokens) attention, an action decoder's cross-attention, the paper Recap's 16 latents over 616 keys.
// Each runs under InferenceMode on one intra-op thread, as the policy runtime does; FLOP/s is a user counter.
//   cmake --build --preset release --target mvam_nn_bench && build/release/bin/mvam_nn_bench
#include <benchmark/benchmark.h>

#include <torch/torch.h>

#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/fused_attention.h"
#include "memoryvam/nn/packed_linear.h"

namespace {

// rows, K, N of a linear.
void linear_args(benchmark::internal::Benchmark* b) {
  for (const auto& s : std::vector<std::vector<int64_t>>{
           {16, 384, 384}, {16, 384, 1536}, {16, 1536, 384}, {1, 384, 512}, {8, 128, 128}, {8, 256, 128},
           {42, 128, 128}, {128, 128, 128}, {128, 256, 128}, {1024, 128, 128}})
    b->Args(s);
}

template <bool kPacked>
void BM_Linear(benchmark::State& state) {
  torch::manual_seed(0);
  const int64_t M = state.range(0), K = state.range(1), N = state.range(2);
  // Ordinary tensors, as a module's parameters are (packed_linear leaves inference tensors to torch).
  const at::Tensor x = torch::randn({1, M, K}), w = torch::randn({N, K}), b = torch::randn({N});
  c10::InferenceMode inference;
  if (kPacked && !mvam::nn::packed_linear_applies(x, w, b)) {
    state.SkipWithError("packed_linear does not apply here (no AVX-512F or AVX2?)");
    return;
  }
  // The weight is packed once, on the first call, as in the runtime.
  for (auto _ : state) {
    at::Tensor y = kPacked ? mvam::nn::packed_linear(x, w, b) : torch::nn::functional::linear(x, w, b);
    benchmark::DoNotOptimize(y.data_ptr());
  }
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * M * K * N * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK_TEMPLATE(BM_Linear, false)->Name("TorchLinear")->Apply(linear_args);
BENCHMARK_TEMPLATE(BM_Linear, true)->Name("PackedLinear")->Apply(linear_args);

// B, H, N (queries), M (keys), dh of an attention, its operands laid out as split_heads leaves them.
void attention_args(benchmark::internal::Benchmark* b) {
  for (const auto& s : std::vector<std::vector<int64_t>>{
           {16, 4, 8, 8, 32}, {8, 4, 16, 16, 32}, {1, 4, 8, 42, 32}, {1, 4, 128, 24, 32}, {1, 8, 16, 616, 64}})
    b->Args(s);
}

template <bool kFused>
void BM_Attention(benchmark::State& state) {
  c10::InferenceMode inference;
  torch::manual_seed(0);
  const int64_t B = state.range(0), H = state.range(1), N = state.range(2), M = state.range(3), dh = state.range(4);
  const auto heads = [&](int64_t L) { return torch::randn({B, L, H, dh}).transpose(1, 2); };
  const at::Tensor q = heads(N), k = heads(M), v = heads(M);
  for (auto _ : state) {
    // Both merge the heads back to [B, N, H·dh], as every caller does (free for the fused kernel's layout).
    const at::Tensor o = kFused ? mvam::nn::fused_attention(q, {{k, v, {}}}) : mvam::nn::reference_attention(q, k, v);
    at::Tensor merged = o.transpose(1, 2).reshape({B, N, H * dh});
    benchmark::DoNotOptimize(merged.data_ptr());
  }
  state.counters["GFLOP/s"] =
      benchmark::Counter(4.0 * B * H * N * M * dh * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK_TEMPLATE(BM_Attention, false)->Name("ReferenceAttention")->Apply(attention_args);
BENCHMARK_TEMPLATE(BM_Attention, true)->Name("FusedAttention")->Apply(attention_args);

}  // namespace

int main(int argc, char** argv) {
  torch::set_num_threads(1);  // the policy runtime's intra-op threads
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
