// Image autoencoder: shapes, the KL term by hand, latent scaling, and that it learns.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/backbone/video_backbone.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "support/fixture.h"

namespace bb = mvam::backbone;

TEST(ImageAutoencoder, ShapesFromThePresets) {
  torch::manual_seed(0);
  const auto cfg = mvam::core::Config::load_preset("tiny");
  const auto opts = bb::ImageAutoencoderOptions::from(cfg);
  EXPECT_EQ(opts.downsample_factor(), 8);
  EXPECT_EQ(opts.latent_size(), 8);
  bb::ImageAutoencoder ae(opts);
  const auto frames = torch::rand({2, 3, 64, 64}) * 2 - 1;
  const auto post = ae->encode(frames);
  EXPECT_EQ(post.mean.sizes(), (std::vector<int64_t>{2, 4, 8, 8}));
  EXPECT_EQ(post.logvar.sizes(), (std::vector<int64_t>{2, 4, 8, 8}));
  EXPECT_EQ(ae->decode(post.mean).sizes(), frames.sizes());
  EXPECT_THROW(ae->encode(torch::zeros({1, 3, 60, 60})), mvam::Error);
  EXPECT_THROW(ae->encode(torch::zeros({1, 4, 64, 64})), mvam::Error);
  // The analytic count used by `memoryvam info` matches the built module.
  EXPECT_EQ(bb::parameter_counts(cfg)[0].second, mvam::core::count_parameters(*ae));
  const auto small = mvam::core::Config::load_preset("small");
  EXPECT_EQ(bb::parameter_counts(small)[0].second,
            mvam::core::count_parameters(*bb::ImageAutoencoder(bb::ImageAutoencoderOptions::from(small))));
}

TEST(ImageAutoencoder, KlByHand) {
  // KL(N(μ, e^{lv}) ‖ N(0, 1)) = ½(μ² + e^{lv} − 1 − lv) per element: μ = 1, lv = 0 → ½; μ = 0, lv = ln 2 → ½(1 − ln 2).
  bb::LatentPosterior p{torch::ones({2, 1, 2, 2}), torch::zeros({2, 1, 2, 2})};
  EXPECT_TRUE(mvam::test::all_close(p.kl(), torch::full({2}, 2.0f), 1e-6));
  p.mean.zero_();
  p.logvar.fill_(std::log(2.0));
  EXPECT_TRUE(mvam::test::all_close(p.kl(), torch::full({2}, 4 * 0.5f * (1 - std::log(2.0f))), 1e-6));
}

TEST(ImageAutoencoder, FramesToModelMapsBytesToUnitRange) {
  auto f = torch::zeros({1, 2, 2, 3}, torch::kByte);
  f[0][0][0][0] = 255;
  const auto x = bb::frames_to_model(f);
  EXPECT_EQ(x.sizes(), (std::vector<int64_t>{1, 3, 2, 2}));
  EXPECT_FLOAT_EQ(x[0][0][0][0].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(x[0][1][0][0].item<float>(), -1.0f);
}

TEST(ImageAutoencoder, LearnsAndCalibratesItsLatentScale) {
  torch::manual_seed(1);
  bb::ImageAutoencoder ae(bb::ImageAutoencoderOptions::from(mvam::core::Config::load_preset("tiny")));
  // Smooth random images: a coarse random field upsampled to 64×64.
  const auto frames = torch::nn::functional::interpolate(
      torch::rand({4, 3, 8, 8}) * 2 - 1,
      torch::nn::functional::InterpolateFuncOptions().size(std::vector<int64_t>{64, 64}).mode(torch::kBilinear).align_corners(false));
  torch::optim::Adam opt(ae->parameters(), torch::optim::AdamOptions(3e-3));
  const double first = ae->loss(frames, false).recon.item<double>();
  double last = first;
  for (int i = 0; i < 60; ++i) {
    opt.zero_grad();
    auto l = ae->loss(frames);
    l.loss.backward();
    opt.step();
    last = l.recon.item<double>();
  }
  std::printf("autoencoder recon MSE: %.4f -> %.4f after 60 steps\n", first, last);
  EXPECT_LT(last, 0.5 * first);
  const double scale = ae->calibrate_latent_scale(frames);
  EXPECT_GT(scale, 0.0);
  EXPECT_NEAR(ae->to_latents(frames).std().item<double>(), 0.5, 1e-3);
  // from_latents undoes the scaling.
  EXPECT_TRUE(mvam::test::all_close(ae->from_latents(ae->to_latents(frames)),
                                    ae->decode(ae->encode(frames).mean).clamp(-1, 1).detach(), 1e-5));
}
