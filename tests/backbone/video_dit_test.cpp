// Video DiT: shapes, appended memory tokens change nothing when masked, the velocity loss by hand, overfitting.
#include <algorithm>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/backbone/video_dit.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "support/fixture.h"
#include "support/video_clip.h"

namespace bb = mvam::backbone;
using mvam::test::make_clip;
using mvam::test::randomize;

namespace {
bb::VideoDiTOptions tiny_dit_options(bool memory) {
  return bb::VideoDiTOptions::from(mvam::core::Config::load_preset("tiny"), memory);
}
}  // namespace

TEST(VideoDiT, ShapesAndFeatures) {
  torch::manual_seed(0);
  const auto o = tiny_dit_options(true);
  bb::VideoDiT dit(o);
  const auto c = make_clip(o, 2, 1);
  bb::DiTBlock block(bb::DiTBlockOptions(32, 32, 2, 16).ffn_mult(2));
  EXPECT_EQ(block(torch::randn({2, 7, 32}), torch::randn({2, 32}), torch::randn({2, 3, 32}), at::Tensor()).sizes(),
            (std::vector<int64_t>{2, 7, 32}));
  const auto [ctx, mask] = dit->conditioning_tokens(c.cond);
  EXPECT_EQ(ctx.sizes(), (std::vector<int64_t>{2, 9, 32}));  // 5 text + 4 memory tokens
  EXPECT_EQ(mask.sizes(), (std::vector<int64_t>{2, 9}));
  const auto pass = dit->forward(dit->assemble_inputs(c.context, c.future), torch::full({2}, 0.5f), c.cond);
  EXPECT_EQ(pass.out.sizes(), (std::vector<int64_t>{2, 4, 4, 8, 8}));
  ASSERT_EQ(pass.hidden.size(), 2u);
  EXPECT_EQ(pass.hidden[0].sizes(), (std::vector<int64_t>{2, 4 * 16, 32}));
  const auto f = dit->features(c.context, c.cond);
  const auto d = dit->feature_dims();
  EXPECT_EQ(f.frame_tokens.sizes(), (std::vector<int64_t>{2, d.num_frames, d.tokens_per_frame, d.token_dim}));
  EXPECT_EQ(f.pooled.sizes(), (std::vector<int64_t>{2, d.pooled_dim}));
  ASSERT_EQ(f.layer_tokens.size(), 2u);
  EXPECT_EQ(f.layer_tokens[1].sizes(), (std::vector<int64_t>{2, d.layer_num_tokens[1], d.layer_dims[1]}));
  EXPECT_EQ(dit->sample(c.context, c.cond, {3, "", 1}).sizes(), c.future.sizes());
  EXPECT_EQ(dit->rollout(c.context, c.cond, 2, {1, "", 0}).sizes(), (std::vector<int64_t>{2, 4, 4, 8, 8}));
  EXPECT_THROW(dit->conditioning_tokens({torch::randn({2, 5, 31}), {}, {}, {}}), mvam::Error);
}

TEST(VideoDiT, MaskedMemoryTokensChangeNothing) {
  torch::manual_seed(0);
  bb::VideoDiT with(tiny_dit_options(true)), without(tiny_dit_options(false));
  randomize(*with, 2);
  auto state = mvam::core::module_state(*with);
  for (const auto& n : with->memory_parameter_names()) state.erase(n);
  mvam::core::load_module_state(*without, state, "the memory model");
  ASSERT_EQ(with->memory_parameter_names().size(), 2u);  // mem_proj weight and bias
  const auto c = make_clip(with->options, 2, 3);
  const auto t = torch::tensor({0.3f, 0.8f});
  torch::NoGradGuard g;
  const auto ref = without->velocity(c.context, c.future, t, c.cond);
  // Masked G: whatever its values, the output does not move (bit-identical across G values) and equals the
  // memoryless model up to float summation order.
  bb::VideoConditioning masked = c.cond;
  masked.memory_mask = torch::zeros({2, 4}, torch::kBool);
  masked.memory_mask[0][1] = true;  // clip 0 keeps one memory token
  masked.memory_mask[1].fill_(false);
  const auto a = with->velocity(c.context, c.future, t, masked);
  masked.memory = masked.memory.clone();
  masked.memory[1].normal_();
  const auto b = with->velocity(c.context, c.future, t, masked);
  EXPECT_TRUE(torch::equal(a[1], b[1]));
  const double diff = mvam::test::max_abs_diff(a[1], ref[1]);
  const double scale = std::max(1.0, ref.abs().max().item<double>());
  std::printf("masked G vs memoryless: max diff %.2e (max |v| %.2f)\n", diff, scale);
  EXPECT_LT(diff, 1e-5 * scale);
  EXPECT_GT(mvam::test::max_abs_diff(a[0], ref[0]), 1e-3);  // the unmasked token does act
  // No G at all: exactly the memoryless model.
  bb::VideoConditioning none = c.cond;
  none.memory = at::Tensor();
  EXPECT_TRUE(torch::equal(with->velocity(c.context, c.future, t, none), ref));
}

TEST(VideoDiT, VelocityLossMatchesTheHandComputedTarget) {
  torch::manual_seed(0);
  const auto o = tiny_dit_options(true);
  bb::VideoDiT dit(o);
  randomize(*dit, 5);
  const auto c = make_clip(o, 2, 4);
  auto gen = at::detail::createCPUGenerator(6);
  bb::NoiseDraw draw{torch::randn(c.future.sizes(), gen, torch::kFloat), torch::tensor({0.25f, 0.9f})};
  torch::NoGradGuard g;
  const auto l = dit->loss(c.context, c.future, c.cond, draw);
  // By hand: x_t = (1 − t)·x0 + t·ε; target v = ε − x0; loss = mean((v̂(x_t, t) − v)²).
  const auto tt = draw.level.view({2, 1, 1, 1, 1});
  const auto xt = (1 - tt) * c.future + tt * draw.noise;
  const auto v = dit->velocity(c.context, xt, draw.level, c.cond);
  const double expected = (v - (draw.noise - c.future)).pow(2).mean().item<double>();
  EXPECT_NEAR(l.loss.item<double>(), expected, 1e-5 * expected);
  // The clean estimate implied by the velocity.
  EXPECT_NEAR(l.mse.item<double>(), (xt - tt * v - c.future).pow(2).mean().item<double>(), 1e-5);
}

TEST(VideoDiT, OverfitsOneBatch) {
  torch::manual_seed(0);
  const auto o = tiny_dit_options(true);
  bb::VideoDiT dit(o);
  const auto c = make_clip(o, 2, 8);
  auto gen = at::detail::createCPUGenerator(9);
  bb::NoiseDraw draw{torch::randn(c.future.sizes(), gen, torch::kFloat), torch::tensor({0.3f, 0.7f})};
  torch::optim::AdamW opt(dit->parameters(), torch::optim::AdamWOptions(3e-3));
  const double first = dit->loss(c.context, c.future, c.cond, draw).loss.item<double>();
  double last = first;
  for (int i = 0; i < 60; ++i) {
    opt.zero_grad();
    auto l = dit->loss(c.context, c.future, c.cond, draw);
    l.loss.backward();
    opt.step();
    last = l.loss.item<double>();
  }
  std::printf("DiT overfit loss: %.4f -> %.4f after 60 steps\n", first, last);
  EXPECT_LT(last, 0.5 * first);
}

TEST(VideoDiT, AnalyticParameterCountsMatchBuiltModels) {
  for (const char* preset : {"tiny", "small"}) {
    const auto cfg = mvam::core::Config::load_preset(preset);
    for (bool mem : {false, true}) {
      const auto o = bb::VideoDiTOptions::from(cfg, mem);
      bb::VideoDiT dit(o);
      const auto [total, memory] = bb::dit_parameter_count(o);
      EXPECT_EQ(total, mvam::core::count_parameters(*dit)) << preset << " memory " << mem;
      EXPECT_EQ(memory, mem ? o.memory_dim * o.text_dim + o.text_dim : 0);
    }
  }
}
