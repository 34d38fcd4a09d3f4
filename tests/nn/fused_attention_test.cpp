#include "memoryvam/nn/fused_attention.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include "memoryvam/core/op_census.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/nn/joint_attention.h"
#include "support/error_of.h"
#include "support/fixture.h"

namespace {

using mvam::nn::AttentionMask;
using mvam::nn::fused_attention;
using mvam::nn::fused_attention_applies;
using mvam::nn::KeyBlock;
using mvam::nn::reference_attention;
using mvam::nn::SimdLimit;

// [B, H, L, dh] laid out as the attention's split_heads leaves it: a transposed view of [B, L, H, dh].
at::Tensor heads(int64_t B, int64_t H, int64_t L, int64_t dh) {
  return torch::randn({B, L, H, dh}).transpose(1, 2);
}

// A mask [B, M] with about a quarter of the keys hidden and, when asked, a batch row with no valid key at all.
at::Tensor random_mask(int64_t B, int64_t M, bool with_empty_row) {
  at::Tensor m = torch::rand({B, M}) > 0.25;
  m.select(1, 0).fill_(true);
  if (with_empty_row) m.select(0, B - 1).fill_(false);
  return m;
}

TEST(FusedAttention, EqualsTheReferenceForEveryHeadWidthAndKeyCount) {
  torch::manual_seed(0);
  torch::NoGradGuard no_grad;
  for (const int64_t dh : {8, 16, 32, 64, 128})
    for (const int64_t M : {1, 7, 8, 9, 42, 616})
      for (const int64_t N : {1, 8, 17}) {
        const int64_t B = 2, H = 3;
        const at::Tensor q = heads(B, H, N, dh), k = heads(B, H, M, dh), v = heads(B, H, M, dh);
        const at::Tensor mask = random_mask(B, M, /*with_empty_row=*/M > 1);
        SCOPED_TRACE("dh " + std::to_string(dh) + ", M " + std::to_string(M) + ", N " + std::to_string(N));
        const at::Tensor expected = reference_attention(q, k, v, AttentionMask::from(mask));
        const at::Tensor unmasked = reference_attention(q, k, v);
        // The CPU's widest variant, and the narrower ones other CPUs run.
        for (const SimdLimit limit : {SimdLimit::kWidest, SimdLimit::kAvx2, SimdLimit::kPortable}) {
          const at::Tensor o = fused_attention(q, {{k, v, mask}}, limit);
          ASSERT_EQ(o.sizes(), (std::vector<int64_t>{B, H, N, dh}));
          EXPECT_TRUE(o.transpose(1, 2).is_contiguous()) << "heads merge back without a copy";
          EXPECT_TRUE(mvam::test::all_close(o, expected, 2e-6, 2e-6)) << static_cast<int>(limit);
          EXPECT_TRUE(mvam::test::all_close(fused_attention(q, {{k, v, {}}}, limit), unmasked, 2e-6, 2e-6));
        }
      }
}

TEST(FusedAttention, ARowWithoutKeysIsZeroAndLargeScoresStayFinite) {
  torch::manual_seed(1);
  torch::NoGradGuard no_grad;
  const at::Tensor q = heads(2, 2, 5, 32) * 40.0, k = heads(2, 2, 9, 32), v = heads(2, 2, 9, 32);
  const at::Tensor mask = random_mask(2, 9, /*with_empty_row=*/true);
  const at::Tensor o = fused_attention(q, {{k, v, mask}});
  EXPECT_TRUE(torch::isfinite(o).all().item<bool>());
  EXPECT_EQ(o.select(0, 1).abs().max().item<float>(), 0.0f);
  EXPECT_TRUE(mvam::test::all_close(o, reference_attention(q, k, v, AttentionMask::from(mask)), 1e-5, 1e-5));
}

TEST(FusedAttention, BlocksShareOneSoftmaxAsOneConcatenatedBlock) {
  torch::manual_seed(2);
  torch::NoGradGuard no_grad;
  const int64_t B = 3, H = 2, N = 6, dh = 16;
  const at::Tensor q = heads(B, H, N, dh);
  const at::Tensor k1 = heads(B, H, 11, dh), v1 = heads(B, H, 11, dh), k2 = heads(B, H, 4, dh),
                   v2 = heads(B, H, 4, dh);
  const at::Tensor mask1 = random_mask(B, 11, /*with_empty_row=*/true);
  // A bool mask on the first block, the same mask as an additive bias, and no mask on the second.
  const at::Tensor as_bias = AttentionMask::from(mask1).bias;
  const at::Tensor both = torch::cat({mask1, torch::ones({B, 4}, torch::kBool)}, 1);
  const at::Tensor expected =
      reference_attention(q, torch::cat({k1, k2}, 2), torch::cat({v1, v2}, 2), AttentionMask::from(both));
  EXPECT_TRUE(mvam::test::all_close(fused_attention(q, {{k1, v1, mask1}, {k2, v2, {}}}), expected, 2e-6, 2e-6));
  EXPECT_TRUE(mvam::test::all_close(fused_attention(q, {{k1, v1, as_bias}, {k2, v2, {}}}), expected, 2e-6, 2e-6));
  // An integer 0/1 mask means what the bool one means.
  EXPECT_TRUE(mvam::test::all_close(fused_attention(q, {{k1, v1, mask1.to(torch::kLong)}, {k2, v2, {}}}), expected,
                                    2e-6, 2e-6));
  // And so does a float 0/1 mask given to joint_attention, as its reference path reads it.
  EXPECT_TRUE(mvam::test::all_close(mvam::nn::joint_attention(q, {k1, v1}, mask1.to(torch::kFloat), {k2, v2}),
                                    expected, 2e-6, 2e-6));
}

TEST(FusedAttention, GivesTheSameBitsOnOneThreadOrTwoAndOnEveryCall) {
  torch::manual_seed(3);
  torch::NoGradGuard no_grad;
  const at::Tensor q = heads(4, 8, 64, 32), k = heads(4, 8, 64, 32), v = heads(4, 8, 64, 32);
  const int threads = at::get_num_threads();
  at::set_num_threads(1);
  const at::Tensor one = fused_attention(q, {{k, v, {}}});
  at::set_num_threads(2);
  const at::Tensor two = fused_attention(q, {{k, v, {}}});
  const at::Tensor again = fused_attention(q, {{k, v, {}}});
  at::set_num_threads(threads);
  EXPECT_TRUE(torch::equal(one, two));
  EXPECT_TRUE(torch::equal(two, again));
}

TEST(FusedAttention, StandsAsideForGradientsOtherTypesAndWidths) {
  const at::Tensor q = heads(1, 2, 3, 8), k = heads(1, 2, 4, 8), v = heads(1, 2, 4, 8);
  EXPECT_TRUE(fused_attention_applies(q, {{k, v, {}}}));
  EXPECT_FALSE(fused_attention_applies(q, {}));
  EXPECT_FALSE(fused_attention_applies(q.to(torch::kDouble), {{k, v, {}}}));
  EXPECT_FALSE(fused_attention_applies(heads(1, 2, 3, 12), {{heads(1, 2, 4, 12), heads(1, 2, 4, 12), {}}}));
  EXPECT_FALSE(fused_attention_applies(heads(1, 2, 3, 136), {{heads(1, 2, 4, 136), heads(1, 2, 4, 136), {}}}));
  EXPECT_FALSE(fused_attention_applies(q.transpose(2, 3), {{k, v, {}}})) << "dh must have unit stride";
  // A gradient to record keeps the reference path; without grad mode the same operands may fuse.
  const at::Tensor qg = q.detach().clone().requires_grad_(true);
  EXPECT_FALSE(fused_attention_applies(qg, {{k, v, {}}}));
  {
    torch::NoGradGuard no_grad;
    EXPECT_TRUE(fused_attention_applies(qg, {{k, v, {}}}));
  }
  // So training's attention still has a gradient.
  mvam::nn::scaled_dot_product_attention(qg, k, v).sum().backward();
  ASSERT_TRUE(qg.grad().defined());
  EXPECT_GT(qg.grad().abs().sum().item<double>(), 0.0);
}

TEST(FusedAttention, ACensusCountsItAsOneOperatorWithTheReferencesFlops) {
  torch::NoGradGuard no_grad;
  const at::Tensor q = heads(2, 3, 5, 16), k1 = heads(2, 3, 7, 16), v1 = heads(2, 3, 7, 16), k2 = heads(2, 3, 4, 16),
                   v2 = heads(2, 3, 4, 16);
  const mvam::core::OpCensus fused = mvam::core::take_op_census([&] { fused_attention(q, {{k1, v1, {}}, {k2, v2, {}}}); });
  EXPECT_EQ(fused.total.ops, 1);
  EXPECT_DOUBLE_EQ(fused.total.flops, 4.0 * 2 * 3 * 5 * (7 + 4) * 16);
  const mvam::core::OpCensus reference =
      mvam::core::take_op_census([&] { reference_attention(q, torch::cat({k1, k2}, 2), torch::cat({v1, v2}, 2)); });
  EXPECT_DOUBLE_EQ(fused.total.flops, reference.total.flops);
  EXPECT_GT(fused.total.bytes, 0.0);
}

TEST(FusedAttention, NamesAMaskOfTheWrongSizeAndOperandsItCannotTake) {
  torch::NoGradGuard no_grad;
  const at::Tensor q = heads(2, 2, 3, 8), k = heads(2, 2, 4, 8), v = heads(2, 2, 4, 8);
  EXPECT_NE(mvam::test::error_of([&] { fused_attention(q, {{k, v, torch::ones({2, 5}, torch::kBool)}}); })
                .find("block 0 mask has 10 elements, expected B × M = 8"),
            std::string::npos);
  EXPECT_NE(mvam::test::error_of([&] { fused_attention(q.to(torch::kDouble), {{k, v, {}}}); })
                .find("use nn::reference_attention otherwise"),
            std::string::npos);
}

}  // namespace
