#include "memoryvam/nn/attention.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/nn/embedding.h"
#include "memoryvam/nn/feed_forward.h"
#include "support/fixture.h"

namespace {

using mvam::nn::Attention;
using mvam::nn::AttentionOptions;

// Reference: per-head softmax attention written out with explicit loops over heads.
at::Tensor reference_attention(Attention& a, const at::Tensor& x, const at::Tensor& ctx) {
  const int64_t H = a->options.num_heads(), dh = a->options.head_dim();
  const at::Tensor q = a->to_q(x), k = a->to_k(ctx), v = a->to_v(ctx);
  std::vector<at::Tensor> heads;
  for (int64_t h = 0; h < H; ++h) {
    const auto qs = q.narrow(2, h * dh, dh), ks = k.narrow(2, h * dh, dh), vs = v.narrow(2, h * dh, dh);
    heads.push_back(torch::softmax(torch::bmm(qs, ks.transpose(1, 2)) / std::sqrt(double(dh)), -1).bmm(vs));
  }
  return a->to_out(torch::cat(heads, 2));
}

TEST(Attention, MatchesPerHeadReference) {
  torch::manual_seed(0);
  Attention a(AttentionOptions(12, 3, 4).context_dim(7).out_dim(5).bias(true));
  const at::Tensor x = torch::randn({2, 6, 12}), ctx = torch::randn({2, 9, 7});
  const at::Tensor y = a(x, ctx);
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 6, 5}));
  EXPECT_TRUE(mvam::test::all_close(y, reference_attention(a, x, ctx), 1e-5));
}

TEST(Attention, MaskedKeysHaveNoInfluence) {
  torch::manual_seed(0);
  Attention a(AttentionOptions(8, 2, 4));
  const at::Tensor x = torch::randn({1, 3, 8});
  at::Tensor ctx = torch::randn({1, 5, 8});
  const at::Tensor mask = torch::tensor({true, true, false, true, false}).view({1, 5});
  const at::Tensor y = a(x, ctx, mask);
  // Changing masked entries changes nothing; the result equals attending to the valid subset only.
  at::Tensor ctx2 = ctx.clone();
  ctx2.index_put_({0, 2}, 100.0);
  EXPECT_TRUE(mvam::test::all_close(a(x, ctx2, mask), y, 1e-6));
  const at::Tensor subset = ctx.index_select(1, torch::tensor({0, 1, 3}));
  EXPECT_TRUE(mvam::test::all_close(a(x, subset), y, 1e-5));
}

TEST(Attention, FullyMaskedRowsGiveZerosNotNaN) {
  Attention a(AttentionOptions(8, 2, 4));
  const at::Tensor y = a(torch::randn({2, 3, 8}), torch::randn({2, 4, 8}), torch::zeros({2, 4}, torch::kBool));
  EXPECT_FALSE(torch::isnan(y).any().item<bool>());
  EXPECT_TRUE(mvam::test::all_close(y, torch::zeros_like(y), 0.0));
}

TEST(Attention, APreparedMaskEqualsMaskedFillBitForBit) {
  // The additive 0 / −inf bias gives exactly the scores masked_fill gives; a reused mask whose rows all have a key
  // drops the empty-row guard, and one with an empty row keeps it; repeated rows equal a repeated mask.
  torch::manual_seed(3);
  const at::Tensor q = torch::randn({3, 2, 5, 4}), k = torch::randn({3, 2, 6, 4}), v = torch::randn({3, 2, 6, 4});
  auto masked_fill_reference = [&](const at::Tensor& mask) {
    const at::Tensor valid = mask.view({mask.size(0), 1, 1, mask.size(1)});
    const at::Tensor scores = torch::matmul(q, k.transpose(-2, -1)) * (1.0 / std::sqrt(4.0));
    at::Tensor attn = torch::softmax(scores.masked_fill(valid.logical_not(), -INFINITY), -1);
    return torch::matmul(torch::where(valid.any(-1, true), attn, torch::zeros_like(attn)), v);
  };
  const at::Tensor some = torch::tensor({1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 1}, torch::kBool).view({3, 6});
  const at::Tensor empty_row = some.clone().index_fill_(0, torch::tensor({1}), false);
  for (const at::Tensor& mask : {some, empty_row}) {
    const at::Tensor want = masked_fill_reference(mask);
    const auto m = mvam::nn::AttentionMask::from(mask);
    EXPECT_TRUE(torch::equal(mvam::nn::scaled_dot_product_attention(q, k, v, m), want));
    EXPECT_TRUE(torch::equal(mvam::nn::scaled_dot_product_attention(q, k, v, m.reused()), want));
    EXPECT_TRUE(torch::equal(mvam::nn::scaled_dot_product_attention(q, k, v, mask), want));
    EXPECT_EQ(m.reused().rows_with_keys.defined(), mask.equal(empty_row));
  }
  EXPECT_TRUE(torch::equal(masked_fill_reference(empty_row)[1], torch::zeros({2, 5, 4})));  // the empty row
  const auto twice = mvam::nn::AttentionMask::from(some).repeat_rows(2);
  EXPECT_TRUE(torch::equal(twice.bias, mvam::nn::AttentionMask::from(some.repeat_interleave(2, 0)).bias));
  EXPECT_FALSE(mvam::nn::AttentionMask::from(at::Tensor()).defined());
}

TEST(Attention, CachedKeyValuesEqualFullForward) {
  Attention a(AttentionOptions(8, 2, 4).context_dim(6));
  const at::Tensor x = torch::randn({2, 3, 8}), ctx = torch::randn({2, 5, 6});
  EXPECT_TRUE(mvam::test::all_close(a->attend(x, a->project_kv(ctx)), a(x, ctx), 0.0));
}

TEST(Attention, RejectsWrongShapes) {
  Attention a(AttentionOptions(8, 2, 4));
  EXPECT_THROW(a(torch::randn({2, 3, 7})), std::exception);
  EXPECT_THROW(a(torch::randn({2, 3, 8}), torch::randn({2, 4, 8}), torch::ones({2, 5}, torch::kBool)), std::exception);
}

TEST(Embedding, SinusoidalValuesByHand) {
  const at::Tensor e = mvam::nn::sinusoidal_embedding(torch::tensor({0.0f, 2.0f}), 4, 100.0);
  // Frequencies 100^(-0/2) = 1 and 100^(-1/2) = 0.1.
  const at::Tensor want = torch::tensor({{1.0f, 1.0f, 0.0f, 0.0f},
                                         {std::cos(2.0f), std::cos(0.2f), std::sin(2.0f), std::sin(0.2f)}});
  EXPECT_TRUE(mvam::test::all_close(e, want, 1e-6));
}

TEST(Embedding, AdaLNStartsAsIdentity) {
  mvam::nn::AdaLNModulation m(mvam::nn::AdaLNModulationOptions(6, 4, 3));
  const auto chunks = m(torch::randn({2, 6}));
  ASSERT_EQ(chunks.size(), 3u);
  const at::Tensor x = torch::randn({2, 5, 4});
  EXPECT_TRUE(mvam::test::all_close(mvam::nn::modulate(x, chunks[0], chunks[1]), x, 0.0));
}

TEST(FeedForward, ComputesLinearGeluLinear) {
  mvam::nn::FeedForward f(mvam::nn::FeedForwardOptions(4, 2).pre_norm(true).bias(false));
  const at::Tensor x = torch::randn({3, 4});
  const at::Tensor h = torch::layer_norm(x, {4}, f->norm->weight, f->norm->bias);
  const at::Tensor want = torch::mm(torch::gelu(torch::mm(h, f->fc1->weight.t())), f->fc2->weight.t());
  EXPECT_TRUE(mvam::test::all_close(f(x), want, 1e-6));
  EXPECT_EQ(f->fc1->weight.sizes(), (std::vector<int64_t>{8, 4}));
}

}  // namespace
