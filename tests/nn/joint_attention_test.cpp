#include "memoryvam/nn/joint_attention.h"

#include <torch/torch.h>

#include "support/fixture.h"

namespace {

using mvam::nn::joint_attention;
using mvam::nn::KeyValue;
using mvam::nn::scaled_dot_product_attention;

KeyValue random_kv(int64_t B, int64_t H, int64_t M, int64_t dh) {
  return {torch::randn({B, H, M, dh}), torch::randn({B, H, M, dh})};
}

// Reference: attention over the concatenated keys, the first set's mask extended with "attend" for the second.
at::Tensor over_concatenation(const at::Tensor& q, const KeyValue& a, const at::Tensor& mask, const KeyValue& b) {
  const at::Tensor m = mask.defined() ? torch::cat({mask, torch::ones({q.size(0), b.k.size(2)}, torch::kBool)}, 1)
                                      : at::Tensor();
  return scaled_dot_product_attention(q, torch::cat({a.k, b.k}, 2), torch::cat({a.v, b.v}, 2), m);
}

TEST(JointAttention, EqualsAttentionOverTheConcatenatedKeys) {
  torch::manual_seed(0);
  const at::Tensor q = torch::randn({2, 3, 4, 8});
  const KeyValue a = random_kv(2, 3, 11, 8), b = random_kv(2, 3, 4, 8);
  const at::Tensor o = joint_attention(q, a, {}, b);
  EXPECT_EQ(o.sizes(), (std::vector<int64_t>{2, 3, 4, 8}));
  EXPECT_TRUE(mvam::test::all_close(o, over_concatenation(q, a, {}, b), 1e-5));
}

TEST(JointAttention, MaskHidesFirstKeysAndAnAllMaskedRowAttendsOnlyToTheSecondSet) {
  torch::manual_seed(1);
  const at::Tensor q = torch::randn({2, 2, 3, 4});
  const KeyValue a = random_kv(2, 2, 5, 4), b = random_kv(2, 2, 3, 4);
  // Row 0 keeps keys 0, 1 and 3; row 1 has no valid first key at all (an empty history).
  const at::Tensor mask = torch::tensor({true, true, false, true, false, false, false, false, false, false}).view({2, 5});
  const at::Tensor o = joint_attention(q, a, mask, b);
  EXPECT_TRUE(mvam::test::all_close(o, over_concatenation(q, a, mask, b), 1e-5));
  const at::Tensor row1 = scaled_dot_product_attention(q.narrow(0, 1, 1), b.k.narrow(0, 1, 1), b.v.narrow(0, 1, 1));
  EXPECT_TRUE(mvam::test::all_close(o.narrow(0, 1, 1), row1, 1e-5));
  // Changing a masked key changes nothing.
  KeyValue a2{a.k.clone(), a.v.clone()};
  a2.k.select(2, 2).add_(100.0);
  a2.v.select(2, 4).add_(-50.0);
  EXPECT_TRUE(mvam::test::all_close(joint_attention(q, a2, mask, b), o, 1e-6));
}

TEST(JointAttention, NonContiguousHeadViewsAsTheProjectionsProduceThem) {
  torch::manual_seed(2);
  // [B, M, H·dh] split into heads is a transposed view; the streaming buffers are narrowed views.
  const at::Tensor q = torch::randn({1, 5, 2 * 4}).view({1, 5, 2, 4}).transpose(1, 2);
  const KeyValue a{torch::randn({1, 9, 8}).view({1, 9, 2, 4}).transpose(1, 2),
                   torch::randn({1, 20, 2, 4}).narrow(1, 0, 9).transpose(1, 2)};
  const KeyValue b{torch::randn({1, 2, 12, 4}).narrow(2, 0, 5), torch::randn({1, 2, 12, 4}).narrow(2, 3, 5)};
  EXPECT_TRUE(mvam::test::all_close(joint_attention(q, a, {}, b),
                                    over_concatenation(q.contiguous(), {a.k.contiguous(), a.v.contiguous()}, {},
                                                       {b.k.contiguous(), b.v.contiguous()}),
                                    1e-5));
}

TEST(JointAttention, GradientsEqualTheConcatenatedReference) {
  torch::manual_seed(3);
  const at::Tensor q = torch::randn({1, 2, 3, 4}, torch::requires_grad());
  const at::Tensor k1 = torch::randn({1, 2, 6, 4}, torch::requires_grad());
  const KeyValue a{k1, torch::randn({1, 2, 6, 4})}, b = random_kv(1, 2, 3, 4);
  const at::Tensor mask = torch::tensor({true, false, true, true, true, false}).view({1, 6});
  const auto grads = [&](const at::Tensor& out) { return torch::autograd::grad({out.square().sum()}, {q, k1}); };
  const auto fast = grads(joint_attention(q, a, mask, b)), ref = grads(over_concatenation(q, a, mask, b));
  EXPECT_TRUE(mvam::test::all_close(fast[0], ref[0], 1e-5));
  EXPECT_TRUE(mvam::test::all_close(fast[1], ref[1], 1e-5));
}

}  // namespace
