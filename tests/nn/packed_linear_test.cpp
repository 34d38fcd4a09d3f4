#include "memoryvam/nn/packed_linear.h"

#include <torch/torch.h>

#include "memoryvam/core/op_census.h"
#include "memoryvam/core/system_info.h"
#include "support/error_of.h"
#include "support/fixture.h"

namespace {

using mvam::nn::packed_linear;
using mvam::nn::packed_linear_applies;
using mvam::nn::packed_linear_supported;
using mvam::nn::SimdLimit;

// The variants this CPU runs: AVX-512 and AVX2 where it has them.
std::vector<SimdLimit> variants() {
  std::vector<SimdLimit> v;
  for (const SimdLimit l : {SimdLimit::kWidest, SimdLimit::kAvx2})
    if (packed_linear_supported(l)) v.push_back(l);
  return v;
}

#define SKIP_WITHOUT_KERNEL() \
  if (variants().empty()) GTEST_SKIP() << "this CPU has neither AVX-512F nor AVX2 + FMA: the layer's forward runs"

TEST(PackedLinear, EqualsTorchsLinearForEveryShapeOnEveryVariant) {
  SKIP_WITHOUT_KERNEL();
  torch::manual_seed(0);
  torch::NoGradGuard no_grad;
  // Rows around the 6-row tile and the 48-row block; features around the 16- and 64-wide panels; odd inputs.
  const std::vector<int64_t> row_counts{1, 2, 5, 6, 7, 13, 47, 48, 49, 128, 300};
  const std::vector<std::pair<int64_t, int64_t>> widths{{16, 1}, {7, 128}, {128, 7}, {128, 128}, {160, 100},
                                                         {384, 1536}, {1536, 64}, {33, 48}};
  for (const SimdLimit limit : variants())
    for (const int64_t rows : row_counts)
      for (const auto& [K, N] : widths) {
        SCOPED_TRACE("variant " + std::to_string(static_cast<int>(limit)) + ", rows " + std::to_string(rows) +
                     ", K " + std::to_string(K) + ", N " + std::to_string(N));
        const at::Tensor x = torch::randn({rows, K}), w = torch::randn({N, K}) / std::sqrt(double(K)),
                         b = torch::randn({N});
        EXPECT_TRUE(mvam::test::all_close(packed_linear(x, w, b, limit), torch::nn::functional::linear(x, w, b),
                                          2e-5, 2e-5));
        EXPECT_TRUE(mvam::test::all_close(packed_linear(x, w, {}, limit), torch::nn::functional::linear(x, w), 2e-5,
                                          2e-5));
      }
}

TEST(PackedLinear, ARowsResultDoesNotDependOnTheRowsBesideItNorOnVariantOrThreads) {
  SKIP_WITHOUT_KERNEL();
  torch::manual_seed(1);
  torch::NoGradGuard no_grad;
  const at::Tensor x = torch::randn({200, 96}), w = torch::randn({136, 96}), b = torch::randn({136});
  const at::Tensor all = packed_linear(x, w, b);
  // Row by row, in odd-sized slices, on the other variant, and on two threads: the same bits.
  for (const int64_t r : {0, 5, 6, 47, 48, 199}) EXPECT_TRUE(torch::equal(packed_linear(x[r], w, b), all[r]));
  EXPECT_TRUE(torch::equal(packed_linear(x.slice(0, 7, 20), w, b), all.slice(0, 7, 20)));
  for (const SimdLimit limit : variants()) EXPECT_TRUE(torch::equal(packed_linear(x, w, b, limit), all));
  const int threads = at::get_num_threads();
  at::set_num_threads(2);
  const at::Tensor two = packed_linear(torch::randn({2000, 96}).copy_(x.repeat({10, 1})), w, b);
  at::set_num_threads(threads);
  EXPECT_TRUE(torch::equal(two.slice(0, 0, 200), all));
  EXPECT_TRUE(torch::equal(two.slice(0, 1800, 2000), all));
}

TEST(PackedLinear, KeepsLeadingDimensionsAndReadsStridedRows) {
  SKIP_WITHOUT_KERNEL();
  torch::manual_seed(2);
  torch::NoGradGuard no_grad;
  torch::nn::Linear layer(48, 20);
  // [B, L, K] rows, a transposed view whose rows are not contiguous, and a column slice (stride ≠ 1 along K).
  const at::Tensor x = torch::randn({2, 3, 48}), xt = torch::randn({3, 2, 48}).transpose(0, 1),
                   xs = torch::randn({4, 96}).slice(1, 0, 96, 2);
  const at::Tensor y = mvam::nn::linear(layer, x);
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 3, 20}));
  EXPECT_TRUE(mvam::test::all_close(y, layer(x), 1e-5, 1e-5));
  EXPECT_TRUE(mvam::test::all_close(mvam::nn::linear(layer, xt), layer(xt), 1e-5, 1e-5));
  EXPECT_TRUE(mvam::test::all_close(mvam::nn::linear(layer, xs), layer(xs), 1e-5, 1e-5));
  EXPECT_TRUE(torch::equal(mvam::nn::linear(layer, x), y));  // deterministic
  EXPECT_EQ(mvam::nn::linear(layer, torch::randn({0, 48})).sizes(), (std::vector<int64_t>{0, 20}));
}

TEST(PackedLinear, RepacksAWeightThatChangedAndDropsOneThatWasFreed) {
  SKIP_WITHOUT_KERNEL();
  torch::NoGradGuard no_grad;
  mvam::nn::clear_packed_weight_cache();
  const at::Tensor x = torch::randn({3, 32});
  {
    torch::nn::Linear layer(32, 24);
    mvam::nn::linear(layer, x);
    const auto held = mvam::nn::packed_weight_cache_stats();
    EXPECT_EQ(held.weights, 1);
    // 24 features padded to whole vectors: 32 on AVX-512 (two of 16), 24 on AVX2 (three of 8); K = 32 inputs each.
    EXPECT_GE(held.bytes, 24 * 32 * 4);
    EXPECT_LE(held.bytes, 32 * 32 * 4);
    // An in-place change (as loading a checkpoint or an optimiser step makes) is seen on the next call.
    layer->weight.mul_(-2.0);
    EXPECT_TRUE(mvam::test::all_close(mvam::nn::linear(layer, x), layer(x), 1e-5, 1e-5));
    layer->weight.set_data(torch::randn({24, 32}));  // new storage under the same tensor
    EXPECT_TRUE(mvam::test::all_close(mvam::nn::linear(layer, x), layer(x), 1e-5, 1e-5));
  }
  // The layer is gone: its copy goes with the next weight packed.
  torch::nn::Linear other(32, 8);
  mvam::nn::linear(other, x);
  EXPECT_EQ(mvam::nn::packed_weight_cache_stats().weights, 1);
  mvam::nn::clear_packed_weight_cache();
  EXPECT_EQ(mvam::nn::packed_weight_cache_stats().weights, 0);
}

TEST(PackedLinear, StandsAsideForGradientsAndOtherTensors) {
  torch::nn::Linear layer(32, 8);
  const at::Tensor x = torch::randn({4, 32});
  // Parameters require gradients: with grad mode on, the layer's own forward records the graph.
  EXPECT_FALSE(packed_linear_applies(x, layer->weight));
  mvam::nn::linear(layer, x).sum().backward();
  ASSERT_TRUE(layer->weight.grad().defined());
  torch::NoGradGuard no_grad;
  EXPECT_EQ(packed_linear_applies(x, layer->weight), packed_linear_supported());
  EXPECT_FALSE(packed_linear_applies(x, layer->weight, {}, SimdLimit::kPortable));
  EXPECT_FALSE(packed_linear_applies(x.to(torch::kDouble), layer->weight.to(torch::kDouble)));
  EXPECT_FALSE(packed_linear_applies(x, torch::randn({32, 8}).t()));  // a weight that is not contiguous
  EXPECT_FALSE(packed_linear_applies(torch::randn({4, 31}), layer->weight));
  at::Tensor inference_weight;
  {
    c10::InferenceMode inference;
    inference_weight = torch::randn({8, 32});
  }
  EXPECT_FALSE(packed_linear_applies(x, inference_weight));  // no version counter to tell the cache of a change
}

// One BLAS thread for a scope (the training path's condition), the previous count restored after.
class OneBlasThread {
 public:
  OneBlasThread() : before_(mvam::core::blas_threads()) { mvam::core::set_blas_threads(1); }
  ~OneBlasThread() {
    if (before_ > 0) mvam::core::set_blas_threads(before_);
  }

 private:
  int before_;
};

TEST(PackedLinear, TrainsWithTorchsGradientsWhereTheBlasRunsOneThread) {
  SKIP_WITHOUT_KERNEL();
  const OneBlasThread one;
  if (mvam::core::blas_threads() != 1) GTEST_SKIP() << "this BLAS reports no thread count";
  torch::manual_seed(3);
  for (const auto& [rows, K, N] : std::vector<std::tuple<int64_t, int64_t, int64_t>>{
           {1, 16, 8}, {7, 33, 20}, {48, 128, 128}, {300, 96, 136}, {0, 16, 8}}) {
    SCOPED_TRACE("rows " + std::to_string(rows) + ", K " + std::to_string(K) + ", N " + std::to_string(N));
    torch::nn::Linear layer(K, N);
    const at::Tensor x0 = torch::randn({2, rows, K}), dy = torch::randn({2, rows, N});
    ASSERT_TRUE(mvam::nn::packed_linear_trains(x0.requires_grad_(true), layer->weight, layer->bias));
    // The kernel's gradients against torch's, for the input, the weight and the bias.
    const auto grads = [&](bool kernel) {
      layer->zero_grad();
      const at::Tensor x = x0.detach().clone().requires_grad_(true);
      const at::Tensor y = kernel ? mvam::nn::linear(layer, x) : layer->forward(x);
      y.backward(dy);
      return std::make_tuple(y.detach(), x.grad(), layer->weight.grad().clone(), layer->bias.grad().clone());
    };
    const auto [y1, dx1, dw1, db1] = grads(true);
    const auto [y0, dx0, dw0, db0] = grads(false);
    EXPECT_TRUE(mvam::test::all_close(y1, y0, 2e-5, 2e-5));
    EXPECT_TRUE(mvam::test::all_close(dx1, dx0, 2e-5, 2e-5));
    EXPECT_TRUE(mvam::test::all_close(dw1, dw0, 1e-4, 1e-4)) << "max |diff| " << mvam::test::max_abs_diff(dw1, dw0);
    EXPECT_TRUE(mvam::test::all_close(db1, db0, 1e-5, 1e-5));
  }
  // A frozen layer still passes the input's gradient; an input without one still trains the weight.
  torch::nn::Linear frozen(32, 16);
  frozen->weight.requires_grad_(false);
  frozen->bias.requires_grad_(false);
  const at::Tensor x = torch::randn({5, 32}).requires_grad_(true);
  mvam::nn::linear(frozen, x).sum().backward();
  EXPECT_TRUE(mvam::test::all_close(x.grad(), frozen->weight.sum(0).expand({5, 32}), 1e-5, 1e-5));
  torch::nn::Linear open(32, 16);
  mvam::nn::linear(open, torch::randn({5, 32})).sum().backward();
  EXPECT_TRUE(open->weight.grad().defined());
  // A layer without a bias.
  torch::nn::Linear plain(torch::nn::LinearOptions(32, 16).bias(false));
  const at::Tensor xp = torch::randn({5, 32});
  mvam::nn::linear(plain, xp).sum().backward();
  const at::Tensor dw = plain->weight.grad().clone();
  plain->zero_grad();
  plain->forward(xp).sum().backward();
  EXPECT_TRUE(mvam::test::all_close(dw, plain->weight.grad(), 1e-5, 1e-5));
  // create_graph: the backward is a differentiable graph, so a second derivative is libtorch's.
  const at::Tensor w = torch::randn({4, 6}).requires_grad_(true);
  torch::nn::Linear second(6, 4);
  second->weight.set_data(w.detach());
  const at::Tensor xs = torch::randn({3, 6}).requires_grad_(true);
  const at::Tensor gx = torch::autograd::grad({mvam::nn::linear(second, xs).pow(2).sum()}, {xs}, {}, true, true)[0];
  EXPECT_TRUE(gx.requires_grad());
  gx.sum().backward();
  EXPECT_TRUE(second->weight.grad().defined());
}

TEST(PackedLinear, TrainsThroughTorchWithTwoBlasThreads) {
  const int before = mvam::core::blas_threads();
  if (before == 0) GTEST_SKIP() << "this BLAS reports no thread count";
  mvam::core::set_blas_threads(2);
  torch::nn::Linear layer(32, 8);
  EXPECT_FALSE(mvam::nn::packed_linear_trains(torch::randn({4, 32}), layer->weight, layer->bias));
  mvam::core::set_blas_threads(before);
}

TEST(PackedLinear, ACensusCountsItAsOneOperatorWithItsFlops) {
  SKIP_WITHOUT_KERNEL();
  torch::NoGradGuard no_grad;
  const at::Tensor x = torch::randn({5, 64}), w = torch::randn({24, 64});
  const mvam::core::OpCensus c = mvam::core::take_op_census([&] { packed_linear(x, w, {}); });
  EXPECT_EQ(c.total.ops, 1);
  EXPECT_DOUBLE_EQ(c.total.flops, 2.0 * 5 * 64 * 24);
  EXPECT_DOUBLE_EQ(c.total.flops, mvam::core::count_flops([&] { torch::nn::functional::linear(x, w); }));
}

TEST(PackedLinear, NamesWhatItCannotTake) {
  torch::NoGradGuard no_grad;
  const std::string e = mvam::test::error_of([] { packed_linear(torch::randn({2, 24}), torch::randn({3, 25}), {}); });
  EXPECT_NE(e.find("x [..., K] and weight [N, K]"), std::string::npos) << e;
  if (packed_linear_supported()) {
    const std::string b =
        mvam::test::error_of([] { packed_linear(torch::randn({2, 32}), torch::randn({3, 32}), torch::randn({4})); });
    EXPECT_NE(b.find("bias must be a contiguous float32 [N = 3]"), std::string::npos) << b;
  }
}

}  // namespace
