// Video UNet: shapes through every block, Pathway 1 zero-effect rules, EDM loss by hand, overfitting.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/backbone/decoupled_cross_attention.h"
#include "memoryvam/backbone/video_unet.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "support/fixture.h"
#include "support/video_clip.h"

namespace bb = mvam::backbone;
using mvam::test::make_clip;
using mvam::test::randomize;

namespace {
bb::VideoUNetOptions tiny_unet_options(bool memory) {
  return bb::VideoUNetOptions::from(mvam::core::Config::load_preset("tiny"), memory);
}
bb::NoiseDraw fixed_draw(const mvam::test::VideoClip& c, uint64_t seed) {
  auto gen = at::detail::createCPUGenerator(seed);
  return {torch::randn(c.future.sizes(), gen, torch::kFloat), torch::tensor({0.3f, 2.0f}).narrow(0, 0, c.future.size(0))};
}
}  // namespace

TEST(VideoUNet, ResBlockAndSpatioTemporalBlockShapes) {
  bb::ResBlock rb(bb::ResBlockOptions(8, 16).emb_dim(12));
  EXPECT_EQ(rb(torch::randn({6, 8, 4, 4}), torch::randn({6, 12})).sizes(), (std::vector<int64_t>{6, 16, 4, 4}));
  EXPECT_THROW(rb(torch::randn({6, 9, 4, 4}), torch::randn({6, 12})), mvam::Error);
  bb::SpatioTemporalBlock st(bb::SpatioTemporalBlockOptions(16, 10, 2, 8).memory_dim(6).ffn_mult(2));
  bb::VideoConditioning cond{torch::randn({2, 3, 10}), {}, torch::randn({2, 5, 6}), {}};
  EXPECT_EQ(st(torch::randn({6, 16, 4, 4}), 3, cond).sizes(), (std::vector<int64_t>{6, 16, 4, 4}));
  EXPECT_THROW(st(torch::randn({7, 16, 4, 4}), 3, cond), mvam::Error);  // 7 rows are not 2 clips × 3 frames
  bb::DecoupledCrossAttention ca(bb::DecoupledCrossAttentionOptions(16, 10, 2, 8).memory_dim(6));
  EXPECT_EQ(ca(torch::randn({2, 7, 16}), torch::randn({2, 3, 10}), at::Tensor(), torch::randn({2, 5, 6})).sizes(),
            (std::vector<int64_t>{2, 7, 16}));
  EXPECT_THROW(ca(torch::randn({2, 7, 16}), torch::randn({2, 3, 10}), at::Tensor(), torch::randn({2, 5, 7})), mvam::Error);
}

TEST(VideoUNet, MemoryKeyValuesStartAsTheTextKeyValues) {
  // Equal widths: an exact copy. d > D_text: the first D_text columns are copied.
  bb::DecoupledCrossAttention same(bb::DecoupledCrossAttentionOptions(16, 8, 2, 4).memory_dim(8));
  EXPECT_TRUE(torch::equal(same->to_k_mem->weight, same->to_k->weight));
  EXPECT_TRUE(torch::equal(same->to_v_mem->weight, same->to_v->weight));
  bb::DecoupledCrossAttention wide(bb::DecoupledCrossAttentionOptions(16, 8, 2, 4).memory_dim(12));
  EXPECT_TRUE(torch::equal(wide->to_k_mem->weight.narrow(1, 0, 8), wide->to_k->weight));
  // With G = the text tokens and equal widths, the memory branch equals the text branch: O = to_out((1+s)·A).
  bb::DecoupledCrossAttention plain(bb::DecoupledCrossAttentionOptions(16, 8, 2, 4));
  torch::NoGradGuard g;
  plain->to_q->weight.copy_(same->to_q->weight);
  plain->to_k->weight.copy_(same->to_k->weight);
  plain->to_v->weight.copy_(same->to_v->weight);
  plain->to_out->weight.copy_(same->to_out->weight * 1.5);
  plain->to_out->bias.copy_(same->to_out->bias);
  same->options.memory_scale(0.5);
  const auto x = torch::randn({2, 3, 16}), text = torch::randn({2, 4, 8});
  EXPECT_TRUE(mvam::test::all_close(same(x, text, at::Tensor(), text), plain(x, text), 1e-5));
}

TEST(VideoUNet, ShapesAndFeaturesMatchTheDeclaredDims) {
  torch::manual_seed(0);
  const auto o = tiny_unet_options(true);
  bb::VideoUNet unet(o);
  const auto c = make_clip(o, 2, 1);
  const auto& s = o.shape;
  const auto inputs = unet->assemble_inputs(c.context, c.future);
  EXPECT_EQ(inputs.sizes(), (std::vector<int64_t>{2, 4, 9, 8, 8}));
  const auto pass = unet->forward(inputs, torch::zeros({2}), c.cond);
  EXPECT_EQ(pass.out.sizes(), (std::vector<int64_t>{2, 4, 4, 8, 8}));
  EXPECT_EQ(pass.mid.sizes(), (std::vector<int64_t>{8, 32, 4, 4}));
  ASSERT_EQ(pass.up_maps.size(), 2u);
  EXPECT_EQ(pass.up_maps[0].sizes(), (std::vector<int64_t>{8, 32, 4, 4}));
  EXPECT_EQ(pass.up_maps[1].sizes(), (std::vector<int64_t>{8, 16, 8, 8}));
  const auto f = unet->features(c.context, c.cond);
  const auto d = unet->feature_dims();
  EXPECT_EQ(f.frame_tokens.sizes(), (std::vector<int64_t>{2, d.num_frames, d.tokens_per_frame, d.token_dim}));
  EXPECT_EQ(f.frame_tokens.sizes(), (std::vector<int64_t>{2, 4, 16, 48}));
  EXPECT_EQ(f.pooled.sizes(), (std::vector<int64_t>{2, d.pooled_dim}));
  ASSERT_EQ(f.layer_tokens.size(), d.layer_dims.size());
  for (size_t i = 0; i < f.layer_tokens.size(); ++i)
    EXPECT_EQ(f.layer_tokens[i].sizes(), (std::vector<int64_t>{2, d.layer_num_tokens[i], d.layer_dims[i]}));
  // Features are deterministic for a seed and depend on it.
  EXPECT_TRUE(torch::equal(f.pooled, unet->features(c.context, c.cond).pooled));
  EXPECT_FALSE(torch::equal(f.pooled, unet->features(c.context, c.cond, std::nullopt, 1).pooled));
  // Sampling and iterative prediction.
  const auto chunk = unet->sample(c.context, c.cond, {2, "ddim", 3});
  EXPECT_EQ(chunk.sizes(), c.future.sizes());
  EXPECT_TRUE(torch::equal(chunk, unet->sample(c.context, c.cond, {2, "ddim", 3})));
  const auto video = unet->rollout(c.context, c.cond, 3, {1, "euler", 0});
  EXPECT_EQ(video.sizes(), (std::vector<int64_t>{2, 3 * s.future_frames, 4, 8, 8}));
  EXPECT_THROW(unet->loss(c.context.narrow(1, 0, 1), c.future, c.cond), mvam::Error);
}

TEST(VideoUNet, DecoupledBranchHasExactlyNoEffectWhenOff) {
  torch::manual_seed(0);
  bb::VideoUNet with(tiny_unet_options(true)), without(tiny_unet_options(false));
  randomize(*with, 3);
  // The memoryless model gets the same weights (all but the memory K/V).
  auto state = mvam::core::module_state(*with);
  for (const auto& n : with->memory_parameter_names()) state.erase(n);
  mvam::core::load_module_state(*without, state, "the memory model");
  EXPECT_EQ(with->memory_parameters().size(), 2u * 4u);  // k and v in 1 down + 1 mid + 2 up blocks
  const auto c = make_clip(with->options, 2, 5);
  const auto x = c.future + torch::randn_like(c.future);
  const auto sigma = torch::tensor({0.5f, 3.0f});
  torch::NoGradGuard g;
  const auto ref = without->denoise(c.context, x, sigma, c.cond);
  bb::VideoConditioning no_mem = c.cond;
  no_mem.memory = at::Tensor();
  // Memory off (no G): identical.
  EXPECT_TRUE(torch::equal(with->denoise(c.context, x, sigma, no_mem), ref));
  // G fully masked: identical.
  bb::VideoConditioning masked = c.cond;
  masked.memory_mask = torch::zeros({2, 4}, torch::kBool);
  EXPECT_TRUE(torch::equal(with->denoise(c.context, x, sigma, masked), ref));
  // Memory on: it matters.
  const auto on = with->denoise(c.context, x, sigma, c.cond);
  std::printf("memory on vs off: max |ΔD| = %.4f\n", mvam::test::max_abs_diff(on, ref));
  EXPECT_GT(mvam::test::max_abs_diff(on, ref), 1e-3);
  // Scale s = 0: identical.
  with->set_memory_scale(0.0);
  EXPECT_TRUE(torch::equal(with->denoise(c.context, x, sigma, c.cond), ref));
  // One clip's G masked out: that clip matches the memoryless model, the other does not.
  with->set_memory_scale(1.0);
  bb::VideoConditioning half = c.cond;
  half.memory_mask = torch::ones({2, 4}, torch::kBool);
  half.memory_mask[1].fill_(false);
  const auto mixed = with->denoise(c.context, x, sigma, half);
  EXPECT_TRUE(mvam::test::all_close(mixed[1], ref[1], 1e-5));
  EXPECT_GT(mvam::test::max_abs_diff(mixed[0], ref[0]), 1e-3);
}

TEST(VideoUNet, EdmLossMatchesTheHandComputedTarget) {
  torch::manual_seed(0);
  const auto o = tiny_unet_options(true);
  bb::VideoUNet unet(o);
  randomize(*unet, 4);
  const auto c = make_clip(o, 2, 6);
  const auto draw = fixed_draw(c, 7);
  torch::NoGradGuard g;
  const auto l = unet->loss(c.context, c.future, c.cond, draw);
  // By hand: x = x0 + σε; D = c_skip·x + c_out·F(c_in·x, ¼ ln σ); loss_i = λ(σ_i)·mean((D − x0)²).
  const double sd = 0.5;
  double total = 0;
  for (int i = 0; i < 2; ++i) {
    const double s = draw.level[i].item<double>();
    const double c_skip = sd * sd / (s * s + sd * sd), c_out = s * sd / std::sqrt(s * s + sd * sd);
    const double c_in = 1 / std::sqrt(s * s + sd * sd), lambda = (s * s + sd * sd) / (s * s * sd * sd);
    const auto x = (c.future + s * draw.noise).narrow(0, i, 1);
    bb::VideoConditioning ci{c.cond.text_tokens.narrow(0, i, 1), c.cond.text_mask.narrow(0, i, 1),
                             c.cond.memory.narrow(0, i, 1), c.cond.memory_mask.narrow(0, i, 1)};
    const auto raw = unet->forward(unet->assemble_inputs(c.context.narrow(0, i, 1), c_in * x),
                                   torch::full({1}, std::log(s) / 4), ci).out.narrow(1, 2, 2);
    const double li = lambda * (c_skip * x + c_out * raw - c.future.narrow(0, i, 1)).pow(2).mean().item<double>();
    EXPECT_NEAR(l.per_sample[i].item<double>(), li, 1e-4 * li);
    total += li / 2;
  }
  EXPECT_NEAR(l.loss.item<double>(), total, 1e-4 * total);
}

TEST(VideoUNet, OverfitsOneBatchAndResumesToTheSameLoss) {
  torch::manual_seed(0);
  const auto o = tiny_unet_options(true);
  bb::VideoUNet unet(o);
  const auto c = make_clip(o, 2, 8);
  const auto draw = fixed_draw(c, 9);
  torch::optim::AdamW opt(unet->parameters(), torch::optim::AdamWOptions(2e-3));
  const double first = unet->loss(c.context, c.future, c.cond, draw).loss.item<double>();
  double last = first;
  for (int i = 0; i < 40; ++i) {
    opt.zero_grad();
    auto l = unet->loss(c.context, c.future, c.cond, draw);
    l.loss.backward();
    opt.step();
    last = l.loss.item<double>();
  }
  std::printf("UNet overfit loss: %.4f -> %.4f after 40 steps\n", first, last);
  EXPECT_LT(last, 0.5 * first);
  // Weights saved and loaded into a fresh model give the same loss.
  bb::VideoUNet fresh(o);
  mvam::core::load_module_state(*fresh, mvam::core::module_state(*unet), "trained unet");
  torch::NoGradGuard g;
  EXPECT_EQ(fresh->loss(c.context, c.future, c.cond, draw).loss.item<double>(),
            unet->loss(c.context, c.future, c.cond, draw).loss.item<double>());
}

TEST(VideoUNet, AnalyticParameterCountsMatchBuiltModels) {
  for (const char* preset : {"tiny", "small"}) {
    const auto cfg = mvam::core::Config::load_preset(preset);
    for (bool mem : {false, true}) {
      const auto o = bb::VideoUNetOptions::from(cfg, mem);
      bb::VideoUNet unet(o);
      const auto [total, memory] = bb::unet_parameter_count(o);
      EXPECT_EQ(total, mvam::core::count_parameters(*unet)) << preset << " memory " << mem;
      int64_t built_mem = 0;
      for (const auto& p : unet->memory_parameters()) built_mem += p.numel();
      EXPECT_EQ(memory, built_mem) << preset;
    }
  }
}
