#include "memoryvam/nn/few_row_linear.h"

#include <torch/torch.h>

#include "memoryvam/core/op_census.h"
#include "support/error_of.h"
#include "support/fixture.h"

namespace {

using mvam::nn::few_row_linear;
using mvam::nn::few_row_linear_applies;
using mvam::nn::few_row_linear_supported;
using mvam::nn::kFewRowLinearMaxRows;

#define SKIP_WITHOUT_AVX512()                                                         \
  if (!few_row_linear_supported()) GTEST_SKIP() << "this CPU has no AVX-512F: the layer's own forward runs"

TEST(FewRowLinear, EqualsTorchsLinearForEveryRowCountAndWidth) {
  SKIP_WITHOUT_AVX512();
  torch::manual_seed(0);
  torch::NoGradGuard no_grad;
  for (const int64_t rows : std::vector<int64_t>{1, 2, 3, 4, 5, 7, 16, 17, kFewRowLinearMaxRows})
    for (const auto& [K, N] : std::vector<std::pair<int64_t, int64_t>>{{16, 1}, {128, 128}, {384, 1536}, {1536, 7}}) {
      SCOPED_TRACE("rows " + std::to_string(rows) + ", K " + std::to_string(K) + ", N " + std::to_string(N));
      const at::Tensor x = torch::randn({rows, K}), w = torch::randn({N, K}) / std::sqrt(double(K)),
                       b = torch::randn({N});
      EXPECT_TRUE(mvam::test::all_close(few_row_linear(x, w, b), torch::nn::functional::linear(x, w, b), 1e-5, 1e-5));
      EXPECT_TRUE(mvam::test::all_close(few_row_linear(x, w, {}), torch::nn::functional::linear(x, w), 1e-5, 1e-5));
    }
}

TEST(FewRowLinear, KeepsLeadingDimensionsAndReadsStridedRows) {
  SKIP_WITHOUT_AVX512();
  torch::manual_seed(1);
  torch::NoGradGuard no_grad;
  torch::nn::Linear layer(48, 20);
  // [B, L, K] rows, and a transposed view whose rows are not contiguous.
  const at::Tensor x = torch::randn({2, 3, 48}), xt = torch::randn({3, 2, 48}).transpose(0, 1);
  const at::Tensor y = mvam::nn::linear(layer, x);
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 3, 20}));
  EXPECT_TRUE(mvam::test::all_close(y, layer(x), 1e-5, 1e-5));
  EXPECT_TRUE(mvam::test::all_close(mvam::nn::linear(layer, xt), layer(xt), 1e-5, 1e-5));
  // Deterministic: the same bits on every call.
  EXPECT_TRUE(torch::equal(mvam::nn::linear(layer, x), y));
}

TEST(FewRowLinear, StandsAsideForGradientsManyRowsAndOddWidths) {
  torch::nn::Linear layer(32, 8);
  const at::Tensor x = torch::randn({4, 32});
  // Parameters require gradients: with grad mode on, the layer's own forward records the graph.
  EXPECT_FALSE(few_row_linear_applies(x, layer->weight));
  mvam::nn::linear(layer, x).sum().backward();
  ASSERT_TRUE(layer->weight.grad().defined());
  torch::NoGradGuard no_grad;
  EXPECT_EQ(few_row_linear_applies(x, layer->weight), few_row_linear_supported());
  EXPECT_FALSE(few_row_linear_applies(torch::randn({kFewRowLinearMaxRows + 1, 32}), layer->weight));
  EXPECT_FALSE(few_row_linear_applies(torch::randn({4, 24}), torch::randn({8, 24})));  // K not a multiple of 16
  EXPECT_FALSE(few_row_linear_applies(x.to(torch::kDouble), layer->weight.to(torch::kDouble)));
  EXPECT_FALSE(few_row_linear_applies(x, torch::randn({32, 8}).t()));  // a weight that is not contiguous
  // Where it stands aside, linear() is the layer's forward.
  const at::Tensor many = torch::randn({kFewRowLinearMaxRows + 1, 32});
  EXPECT_TRUE(torch::equal(mvam::nn::linear(layer, many), layer(many)));
}

TEST(FewRowLinear, ACensusCountsItAsOneOperatorWithItsFlops) {
  SKIP_WITHOUT_AVX512();
  torch::NoGradGuard no_grad;
  const at::Tensor x = torch::randn({5, 64}), w = torch::randn({24, 64});
  const mvam::core::OpCensus c = mvam::core::take_op_census([&] { few_row_linear(x, w, {}); });
  EXPECT_EQ(c.total.ops, 1);
  EXPECT_DOUBLE_EQ(c.total.flops, 2.0 * 5 * 64 * 24);
  EXPECT_DOUBLE_EQ(c.total.flops, mvam::core::count_flops([&] { torch::nn::functional::linear(x, w); }));
}

TEST(FewRowLinear, NamesWhatItCannotTake) {
  torch::NoGradGuard no_grad;
  const std::string e = mvam::test::error_of([] { few_row_linear(torch::randn({2, 24}), torch::randn({3, 24}), {}); });
  EXPECT_NE(e.find("K a multiple of 16"), std::string::npos) << e;
  if (few_row_linear_supported()) {
    const std::string b =
        mvam::test::error_of([] { few_row_linear(torch::randn({2, 32}), torch::randn({3, 32}), torch::randn({4})); });
    EXPECT_NE(b.find("bias must be a contiguous float32 [N = 3]"), std::string::npos) << b;
  }
}

}  // namespace
