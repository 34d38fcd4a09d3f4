// Frozen frame and text encoders: shapes, determinism, and that object positions stay apart.
#include <cmath>

#include <gtest/gtest.h>
#include <torch/cuda.h>
#include <torch/torch.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/backbone/text_encoder.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/nn/embedding.h"
#include "support/fixture.h"

namespace bb = mvam::backbone;

namespace {
// A 64×64 tabletop: a textured wooden gradient, two grey plates, and a red bowl on plate `bowl_on` (0 or 1).
at::Tensor tabletop(int bowl_on) {
  auto gen = at::detail::createCPUGenerator(99);
  const auto ys = torch::arange(64, torch::kFloat).view({64, 1}).expand({64, 64});
  const auto xs = torch::arange(64, torch::kFloat).view({1, 64}).expand({64, 64});
  at::Tensor img = torch::stack({150 + 0.5 * ys, 100 + 0.3 * ys, 60 + 0.2 * xs}, 2);  // [64, 64, 3]
  img = img + torch::randn({64, 64, 3}, gen, torch::kFloat) * 6.0;
  auto disk = [&](double cy, double cx, double rad, std::vector<float> rgb) {
    const auto in = ((ys - cy).pow(2) + (xs - cx).pow(2)) <= rad * rad;
    for (int c = 0; c < 3; ++c) img.select(2, c).masked_fill_(in, rgb[c]);
  };
  disk(40, 16, 9, {210, 210, 215});
  disk(40, 48, 9, {210, 210, 215});
  disk(40, bowl_on ? 48 : 16, 5, {200, 30, 30});
  return img.clamp(0, 255).to(torch::kByte).unsqueeze(0);  // [1, 64, 64, 3] uint8
}
double cosine(const at::Tensor& a, const at::Tensor& b) {
  return torch::cosine_similarity(a, b, 1).item<double>();
}
}  // namespace

TEST(FrameEncoder, ShapeDeterminismAndScale) {
  bb::RandomConvFrameEncoder enc;
  const auto frames = torch::cat({tabletop(0), tabletop(1)});  // [2, 64, 64, 3]
  const auto e = enc.encode(frames);
  ASSERT_EQ(e.sizes(), (std::vector<int64_t>{2, 512}));
  EXPECT_TRUE(torch::equal(e, enc.encode(frames)));
  EXPECT_TRUE(torch::equal(e, bb::RandomConvFrameEncoder().encode(frames)));  // same seed, same weights
  // Norm rms·√dim = 0.5·√512.
  EXPECT_NEAR(e[0].norm().item<double>(), 0.5 * std::sqrt(512.0), 1e-3);
  // uint8 [B, 3, H, W] and float [-1, 1] [B, 3, H, W] give the same embedding as the dataset layout.
  const auto chw = frames.permute({0, 3, 1, 2}).contiguous();
  EXPECT_TRUE(mvam::test::all_close(enc.encode(chw), e, 1e-5));
  EXPECT_TRUE(mvam::test::all_close(enc.encode(chw.to(torch::kFloat) / 127.5 - 1), e, 1e-5));
  // Another seed is another encoder.
  bb::RandomConvFrameEncoderOptions o;
  o.seed = 5;
  EXPECT_LT(cosine(bb::RandomConvFrameEncoder(o).encode(frames.narrow(0, 0, 1)), e.narrow(0, 0, 1)), 0.5);
  EXPECT_THROW(enc.encode(torch::zeros({2, 64, 64})), mvam::Error);
}

TEST(FrameEncoder, ComputesOnItsDeviceFromFramesOnAnyDevice) {
  bb::RandomConvFrameEncoder enc;
  const at::Tensor frames = torch::randint(0, 256, {2, 64, 64, 3}, torch::kLong).to(torch::kByte);
  EXPECT_TRUE(enc.device().is_cpu());
  const at::Tensor e = enc.encode(frames);
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device here: the GPU half runs under scripts/gpu_check.sh";
  enc.to(torch::kCUDA);
  const at::Tensor g = enc.encode(frames);  // CPU frames, GPU weights
  EXPECT_TRUE(g.is_cuda());
  EXPECT_TRUE(torch::allclose(g.cpu(), e, 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(enc.encode(frames.to(torch::kCUDA)).cpu(), e, 1e-4, 1e-4));
}

TEST(FrameEncoder, ObjectPositionsDoNotCollapse) {
  bb::RandomConvFrameEncoder enc;
  const auto a = enc.encode(tabletop(0)), b = enc.encode(tabletop(1));
  // The same scene with slight pixel noise stays close.
  auto gen = at::detail::createCPUGenerator(1);
  const auto noisy = (tabletop(0).to(torch::kFloat) + torch::randn({1, 64, 64, 3}, gen, torch::kFloat) * 3).clamp(0, 255).to(torch::kByte);
  const double moved = cosine(a, b), jitter = cosine(a, enc.encode(noisy));
  // For comparison: the raw pixels of the two scenes.
  const double pixels = cosine(tabletop(0).flatten(1).to(torch::kFloat), tabletop(1).flatten(1).to(torch::kFloat));
  std::printf("cosine: bowl moved between plates %.3f, pixel jitter %.3f, raw pixels %.3f\n", moved, jitter, pixels);
  EXPECT_LT(moved, 0.9);
  EXPECT_GT(jitter, 0.97);
  EXPECT_GT(jitter - moved, 0.15);  // measured: moved 0.803, jitter 0.998 (raw pixels 0.975)
}

TEST(FrameEncoder, FromConfigChecksTheHistoryWidth) {
  auto cfg = mvam::core::Config::load_preset("tiny");
  EXPECT_EQ(bb::make_frame_encoder(cfg)->dim(), 512);
  cfg.set("frame_encoder.dim=256");
  EXPECT_THROW(bb::make_frame_encoder(cfg), mvam::Error);
}

TEST(TextEncoder, TokensMaskPooledAndDeterminism) {
  bb::HashTextEncoderOptions o;
  o.token_dim = 32;
  o.pooled_dim = 16;
  o.max_length = 8;
  bb::HashTextEncoder enc(o);
  const auto t = enc.encode({"Pick up the bowl.", "swap the 2 bowls on their plates using the empty plate"});
  ASSERT_EQ(t.tokens.sizes(), (std::vector<int64_t>{2, 8, 32}));
  ASSERT_EQ(t.pooled.sizes(), (std::vector<int64_t>{2, 16}));
  EXPECT_EQ(t.mask.sum(1)[0].item<int64_t>(), 4);  // pick, up, the, bowl
  EXPECT_EQ(t.mask.sum(1)[1].item<int64_t>(), 8);  // truncated to max_length
  EXPECT_EQ(t.tokens[0].narrow(0, 4, 4).abs().sum().item<double>(), 0.0);  // padding is zero
  // Same word, same vector before the position code: "the" is word 2 of the first and word 1 of the second.
  const auto pos = 0.5 * mvam::nn::sinusoidal_embedding(torch::arange(8, torch::kFloat), 32);
  EXPECT_TRUE(mvam::test::all_close(t.tokens[0][2] - pos[2], t.tokens[1][1] - pos[1], 1e-6));
  EXPECT_FALSE(mvam::test::all_close(t.tokens[0][3] - pos[3], t.tokens[1][1] - pos[1], 1e-1));
  const auto again = enc.encode({"pick up the BOWL"});
  EXPECT_TRUE(torch::equal(again.tokens[0], t.tokens[0]));
  EXPECT_TRUE(torch::equal(again.pooled[0], t.pooled[0]));
  EXPECT_LT(torch::cosine_similarity(t.pooled[0], t.pooled[1], 0).item<double>(), 0.99);
  EXPECT_THROW(enc.encode({"  ...  "}), mvam::Error);
  EXPECT_EQ(bb::HashTextEncoder::split_words("Put the cream-cheese in 2 baskets!"),
            (std::vector<std::string>{"put", "the", "cream", "cheese", "in", "2", "baskets"}));
}
