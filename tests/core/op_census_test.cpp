// The operator census: FLOPs of matrix products and convolutions by hand, operand bytes, operators the code called
// and their split by user scope.
#include <ATen/record_function.h>

#include <torch/torch.h>

#include "memoryvam/core/op_census.h"
#include "support/fixture.h"

namespace mvam::core {
namespace {

TEST(OpCensus, CountsMatrixProductsByHand) {
  // mm [64, 128] x [128, 32]: 2·64·128·32 FLOPs; its operands 64·128 + 128·32 floats in, 64·32 out.
  auto a = torch::randn({64, 128}), b = torch::randn({128, 32});
  const OpCensus mm = take_op_census([&] { torch::mm(a, b); });
  EXPECT_DOUBLE_EQ(mm.total.flops, 2.0 * 64 * 128 * 32);
  EXPECT_DOUBLE_EQ(mm.total.bytes, 4.0 * (64 * 128 + 128 * 32 + 64 * 32));
  EXPECT_EQ(mm.total.ops, 1);
  // bmm [4, 8, 16] x [4, 16, 2] and baddbmm on the same operands: 2·4·8·16·2 each.
  auto p = torch::randn({4, 8, 16}), q = torch::randn({4, 16, 2}), c = torch::zeros({4, 8, 2});
  EXPECT_DOUBLE_EQ(count_flops([&] { torch::bmm(p, q); }), 2.0 * 4 * 8 * 16 * 2);
  EXPECT_DOUBLE_EQ(count_flops([&] { torch::baddbmm(c, p, q); }), 2.0 * 4 * 8 * 16 * 2);
  // A linear layer on [B, T, in]: 2·B·T·in·out, counted once although linear → addmm (the C++ frontend's Linear
  // module: t, matmul → mm, add_); one operator called.
  torch::nn::Linear fc(24, 40);
  auto x = torch::randn({3, 5, 24});
  EXPECT_DOUBLE_EQ(count_flops([&] { fc(x); }), 2.0 * 3 * 5 * 24 * 40);
  const OpCensus lin = take_op_census([&] { at::linear(x, fc->weight, fc->bias); });
  EXPECT_DOUBLE_EQ(lin.total.flops, 2.0 * 3 * 5 * 24 * 40);
  EXPECT_EQ(lin.total.ops, 1);
  // Matrix-vector and dot products.
  auto v = torch::randn({128});
  EXPECT_DOUBLE_EQ(count_flops([&] { torch::mv(a, v); }), 2.0 * 64 * 128);
  EXPECT_DOUBLE_EQ(count_flops([&] { torch::dot(v, v); }), 2.0 * 128);
  // Elementwise work is operators, not FLOPs.
  const OpCensus elementwise = take_op_census([&] { (a + 1).mul_(2).relu(); });
  EXPECT_EQ(elementwise.total.flops, 0);
  EXPECT_EQ(elementwise.total.ops, 3);
}

TEST(OpCensus, CountsConvolutionsByHand) {
  // conv2d 8 → 6 channels, 3×3, stride 2, padding 1, groups 2, on [2, 8, 9, 11]: output [2, 6, 5, 6];
  // every output element is 4·3·3 multiply-adds.
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(8, 6, 3).stride(2).padding(1).groups(2));
  auto x = torch::randn({2, 8, 9, 11});
  const OpCensus c = take_op_census([&] { EXPECT_EQ(conv(x).sizes(), (at::IntArrayRef{2, 6, 5, 6})); });
  EXPECT_DOUBLE_EQ(c.total.flops, 2.0 * (2 * 6 * 5 * 6) * (4 * 3 * 3));
  EXPECT_DOUBLE_EQ(c.total.bytes, 4.0 * (2 * 8 * 9 * 11 + 6 * 4 * 3 * 3 + 6 + 2 * 6 * 5 * 6));
  EXPECT_EQ(c.total.ops, 1);
  // Transposed 6 → 4 channels, 4×4, stride 2: every input element meets a 4·4·4 slice of the weight.
  torch::nn::ConvTranspose2d up(torch::nn::ConvTranspose2dOptions(6, 4, 4).stride(2));
  auto y = torch::randn({1, 6, 3, 5});
  EXPECT_DOUBLE_EQ(count_flops([&] { up(y); }), 2.0 * (6 * 3 * 5) * (4 * 4 * 4));
  // conv1d and conv3d go through the same operator.
  torch::nn::Conv1d c1(torch::nn::Conv1dOptions(3, 5, 2));
  EXPECT_DOUBLE_EQ(count_flops([&] { c1(torch::randn({1, 3, 7})); }), 2.0 * (5 * 6) * (3 * 2));
  torch::nn::Conv3d c3(torch::nn::Conv3dOptions(2, 3, 1));
  EXPECT_DOUBLE_EQ(count_flops([&] { c3(torch::randn({1, 2, 2, 3, 4})); }), 2.0 * (3 * 24) * 2);
}

TEST(OpCensus, SplitsByTheInnermostUserScopeAndStopsAfterwards) {
  auto a = torch::randn({16, 16});
  const double one = 2.0 * 16 * 16 * 16;
  const OpCensus c = take_op_census([&] {
    torch::mm(a, a);
    {
      RECORD_USER_SCOPE("outer");
      torch::mm(a, a);
      torch::relu(a);
      {
        RECORD_USER_SCOPE("inner");
        torch::mm(a, a);
        torch::mm(a, a);
      }
    }
  });
  EXPECT_DOUBLE_EQ(c.scope("").flops, one);
  EXPECT_DOUBLE_EQ(c.scope("outer").flops, one);
  EXPECT_EQ(c.scope("outer").ops, 2);
  EXPECT_DOUBLE_EQ(c.scope("inner").flops, 2 * one);
  EXPECT_EQ(c.scope("nowhere").ops, 0);
  EXPECT_DOUBLE_EQ(c.total.flops, 4 * one);
  EXPECT_EQ(c.total.ops, 5);
  // The callback is gone: a census after an exception counts only its own work.
  EXPECT_THROW(take_op_census([&] { throw std::runtime_error("x"); }), std::runtime_error);
  EXPECT_DOUBLE_EQ(count_flops([&] { torch::mm(a, a); }), one);
}

}  // namespace
}  // namespace mvam::core
