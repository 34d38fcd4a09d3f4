#include <gtest/gtest.h>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/policy/video_former.h"
#include "support/fixture.h"

using namespace mvam;
using namespace mvam::policy;

namespace {
VideoFormerOptions tiny_former_options() {
  return VideoFormerOptions(/*in_dim=*/12).dim(16).num_latents(3).max_frames(5).num_layers(2).num_heads(2).head_dim(8)
      .ffn_mult(2);
}
}  // namespace

TEST(VideoFormer, OutputShapeIsFramesTimesLatents) {
  torch::manual_seed(0);
  VideoFormer vf(tiny_former_options());
  const at::Tensor z = vf(torch::randn({2, 4, 6, 12}));  // B=2, F=4, N_tok=6, D_vis=12
  EXPECT_EQ(z.sizes(), (std::vector<int64_t>{2, 4 * 3, 16}));
  EXPECT_TRUE(torch::isfinite(z).all().item<bool>());
  // The final LayerNorm (default affine = identity) leaves every token with zero mean and unit variance.
  EXPECT_LT(z.mean(-1).abs().max().item<double>(), 1e-5);
}

// F = r + H_v = 4 + 16 frames of the paper's table, N_lat = 14 each: N_den = 280 tokens of width D = 384.
TEST(VideoFormer, PaperPresetGives280TokensOfWidth384) {
  const auto cfg = core::Config::load_preset("paper");
  const int64_t F = cfg.get<int64_t>("unet.context_frames") + cfg.get<int64_t>("unet.future_frames");
  ASSERT_EQ(F, 20);
  VideoFormerOptions o = VideoFormerOptions::from(cfg);
  o.in_dim(8).max_frames(F).num_layers(1);
  VideoFormer vf(o);
  torch::NoGradGuard no_grad;
  EXPECT_EQ(vf(torch::randn({1, F, 4, 8})).sizes(), (std::vector<int64_t>{1, 280, 384}));
}

TEST(VideoFormer, EveryFrameInfluencesEveryOutputThroughTemporalAttention) {
  torch::manual_seed(1);
  VideoFormer vf(tiny_former_options().num_layers(1));
  torch::NoGradGuard no_grad;
  const at::Tensor x = torch::randn({1, 3, 6, 12});
  at::Tensor y = x.clone();
  y[0][2] = torch::randn({6, 12});  // change only the last frame's tokens (a constant shift would be normalised away)
  const at::Tensor a = vf(x).view({1, 3, 3, 16}), b = vf(y).view({1, 3, 3, 16});
  // Frame 0's latents see frame 2 only via temporal attention: they must change, but less than frame 2's own.
  const double d0 = test::max_abs_diff(a.select(1, 0), b.select(1, 0));
  const double d2 = test::max_abs_diff(a.select(1, 2), b.select(1, 2));
  EXPECT_GT(d0, 1e-6);
  EXPECT_GT(d2, d0);
}

TEST(VideoFormer, RejectsBadInputs) {
  VideoFormer vf(tiny_former_options());
  EXPECT_THROW(vf(torch::randn({1, 6, 6, 12})), Error);  // F = 6 > max_frames = 5
  EXPECT_THROW(vf(torch::randn({1, 4, 6, 11})), Error);  // wrong feature width
  EXPECT_THROW(vf(torch::randn({4, 6, 12})), Error);     // missing frame axis
  EXPECT_THROW(VideoFormer(VideoFormerOptions(0)), Error);  // in_dim unset
}
