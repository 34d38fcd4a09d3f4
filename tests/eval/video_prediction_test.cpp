// Held-out video prediction on the tiny preset and a synthetic dataset: window selection, the scores against a
// by-hand computation, determinism, and that only a model with Pathway 1 reads the history.
#include <cmath>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/metrics/fvd.h"
#include "memoryvam/metrics/image_metrics.h"
#include "memoryvam/metrics/lpips.h"
#include "memoryvam/eval/video_prediction.h"
#include "memoryvam/train/training_data.h"
#include "support/fixture.h"
#include "support/temp_dir.h"
#include "train/synthetic_data.h"

namespace mvam::eval {
namespace {

using mvam::test::tiny_config;

class VideoPrediction : public ::testing::Test {
 protected:
  void SetUp() override {
    file_ = dir_.file("heldout.hdf5");
    data::write_dataset(file_, {test::synthetic_episode(0, 0, 16), test::synthetic_episode(1, 1, 12)});
  }
  test::TempDir dir_;
  std::string file_;
};

TEST_F(VideoPrediction, ClipsAreTheWindowsOfTheHeldOutDemos) {
  core::seed_everything(0);
  train::Stage1Model model(tiny_config("unet", "full"));
  const backbone::VideoShape vs = model->backbone->video_shape();  // tiny: r = 2, H_v = 2
  ASSERT_EQ(vs.context_frames, 2);
  ASSERT_EQ(vs.future_frames, 2);
  auto encoder = backbone::make_frame_encoder(tiny_config("unet", "full"));
  VideoPredictionOptions o;
  o.chunks({1, 2}).windows_per_demo(3);
  PredictionClips c = prediction_clips(encode_heldout({file_}, model->autoencoder, *encoder), vs, o);
  ASSERT_EQ(c.size(), 6);
  // Demo 0 has 16 steps: t in [1, 16 - 1 - 4] = [1, 11], three windows at 1, 6, 11.
  EXPECT_EQ(c.histories[0].size(0), 2);
  EXPECT_EQ(c.histories[1].size(0), 7);
  EXPECT_EQ(c.histories[2].size(0), 12);
  // Demo 1 has 12 steps: t in [1, 7] at 1, 4, 7.
  EXPECT_EQ(c.histories[5].size(0), 8);
  EXPECT_EQ(c.tasks[0], "slide_right");
  EXPECT_EQ(c.tasks[5], "slide_down");
  EXPECT_EQ(c.future_latents.sizes(), (at::IntArrayRef{6, 4, vs.channels, vs.height, vs.width}));
  EXPECT_EQ(c.future_frames.sizes(), (at::IntArrayRef{6, 4, 3, 64, 64}));
  // Window 1 of demo 0 (t = 6): context = latents of frames 5, 6; future frames 7..10 in [0, 1].
  const data::Episode ep = data::read_dataset(file_)[0];
  torch::NoGradGuard g;
  const at::Tensor x = train::frames_for_autoencoder(ep.agentview_rgb, 64);
  EXPECT_TRUE(test::all_close(c.context[1], model->autoencoder->to_latents(x.narrow(0, 5, 2)), 1e-5));
  EXPECT_TRUE(test::all_close(c.future_frames[1], x.narrow(0, 7, 4).add(1).div(2), 1e-6));
  EXPECT_TRUE(test::all_close(c.histories[1], encoder->encode(ep.agentview_rgb.narrow(0, 0, 7)), 1e-5));
  // A rollout longer than every demo is refused with the fix.
  o.chunks({8});
  EXPECT_THROW(prediction_clips(encode_heldout({file_}, model->autoencoder, *encoder), vs, o), Error);
}

TEST_F(VideoPrediction, ScoresMatchAByHandComputation) {
  core::seed_everything(0);
  train::Stage1Model model(tiny_config("unet", "full"));
  auto encoder = backbone::make_frame_encoder(tiny_config("unet", "full"));
  VideoPredictionOptions o;
  o.chunks({1, 2}).windows_per_demo(2).batch_size(4).seed(7);
  PredictionClips c = prediction_clips(encode_heldout({file_}, model->autoencoder, *encoder),
      model->backbone->video_shape(), o);
  ASSERT_EQ(c.size(), 4);
  VideoPredictionResult r = evaluate_video_prediction(*model, c, o);
  EXPECT_TRUE(r.memory);
  ASSERT_EQ(r.rows.size(), 6u);  // (slide_down, slide_right, all) × (1, 2 chunks)
  EXPECT_EQ(r.rows[4].task, "all");
  EXPECT_EQ(r.rows[4].clips, 4);
  EXPECT_EQ(r.rows[5].frames, 4);

  // By hand: the same rollout (one batch of 4, seed 7 + 0), 2-chunk scores over all clips.
  torch::NoGradGuard g;
  model->eval();
  auto text = model->text_encoder->encode(c.instructions);
  const auto& ho = model->memory_config.history;
  memory::RecapOutput G = model->recap(memory::pad_histories(c.histories, ho.t_max(), ho.overflow()));
  backbone::SampleOptions so;
  so.seed = 7;
  at::Tensor pred = model->backbone->rollout(c.context, {text.tokens, text.mask, G.tokens, G.mask}, 2, so);
  const double mse = (pred - c.future_latents).pow(2).mean().item<double>();
  at::Tensor rgb = model->autoencoder->from_latents(pred.select(1, 3)).add(1).div(2).clamp(0, 1);
  const double s = metrics::ssim(rgb, c.future_frames.select(1, 3)).mean().item<double>();
  const double p = metrics::psnr(rgb, c.future_frames.select(1, 3)).mean().item<double>();
  EXPECT_NEAR(r.rows[5].latent_mse, mse, 1e-6 * std::max(1.0, mse));
  EXPECT_NEAR(r.rows[5].ssim, s, 1e-6);
  EXPECT_NEAR(r.rows[5].psnr, p, 1e-5);
  // Deterministic for a seed.
  VideoPredictionResult again = evaluate_video_prediction(*model, c, o);
  EXPECT_EQ(again.rows[5].latent_mse, r.rows[5].latent_mse);

  // The table has a row per task and model and three columns per length.
  Table t = video_prediction_table({{"full", r}});
  EXPECT_EQ(t.rows.size(), 3u);
  EXPECT_EQ(t.columns.size(), 4u + 2u * 3u);
  EXPECT_EQ(t.columns[4], "MSE @2");
  const std::string notes = fmt::format("{}", fmt::join(t.notes, "\n"));
  EXPECT_NE(notes.find("LPIPS skipped"), std::string::npos) << notes;
  EXPECT_NE(notes.find("FVD skipped"), std::string::npos) << notes;
}

// With weights, LPIPS (last frame) and FVD (all frames, all clips) are scored on the same rollout as the other
// metrics: by hand with the small golden LPIPS net and TorchScript feature network the metric tests use.
TEST_F(VideoPrediction, LpipsAndFvdAreScoredWhenTheirWeightsAreGiven) {
  const std::string golden = std::string(MVAM_TEST_DATA_DIR) + "/golden/eval/";
  core::seed_everything(0);
  train::Stage1Model model(tiny_config("unet", "full"));
  auto encoder = backbone::make_frame_encoder(tiny_config("unet", "full"));
  VideoPredictionOptions o;
  o.chunks({1, 2}).windows_per_demo(2).batch_size(4).seed(7);
  o.lpips_weights(golden + "lpips_weights.safetensors").fvd_network(golden + "tiny_video_features.pt").fvd_size(32);
  PredictionClips c = prediction_clips(encode_heldout({file_}, model->autoencoder, *encoder),
      model->backbone->video_shape(), o);
  const VideoPredictionResult r = evaluate_video_prediction(*model, c, o);
  ASSERT_EQ(r.rows.size(), 6u);
  EXPECT_TRUE(std::isnan(r.rows[1].fvd));  // per task: none
  EXPECT_FALSE(std::isnan(r.rows[1].lpips));

  torch::NoGradGuard g;
  model->eval();
  const at::Tensor pred = predict_clips(*model, c.context, c.instructions, c.histories, 2, 0, 7);
  const at::Tensor rgb =
      model->autoencoder->from_latents(pred.flatten(0, 1)).add(1).div(2).clamp(0, 1).view({4, 4, 3, 64, 64});
  auto lpips = metrics::load_lpips(golden + "lpips_weights.safetensors");
  const double lp = lpips->forward(rgb.select(1, 3), c.future_frames.select(1, 3)).mean().item<double>();
  EXPECT_NEAR(r.rows[5].lpips, lp, 1e-6);
  metrics::TorchScriptVideoFeatures net(golden + "tiny_video_features.pt");
  auto small = [](const at::Tensor& v) {
    return torch::nn::functional::interpolate(
               v.flatten(0, 1), torch::nn::functional::InterpolateFuncOptions()
                                    .size(std::vector<int64_t>{32, 32}).mode(torch::kBilinear).align_corners(false))
        .view({4, 4, 3, 32, 32});
  };
  const double fvd = metrics::frechet_distance(net.features(small(c.future_frames)), net.features(small(rgb)));
  EXPECT_NEAR(r.rows[5].fvd, fvd, 1e-6 * std::max(1.0, fvd));
  EXPECT_GT(fvd, 0.0);

  // The table gains the two columns per length, FVD on the "all" row only.
  const Table t = video_prediction_table({{"full", r}});
  ASSERT_EQ(t.columns.size(), 4u + 2u * 5u);
  EXPECT_EQ(t.columns[7], "LPIPS @2");
  EXPECT_EQ(t.columns[8], "FVD @2");
  EXPECT_TRUE(t.rows[0][8].is_missing);
  EXPECT_FALSE(t.rows[2][8].is_missing);
  // A file that is not LPIPS weights is a one-line error naming what is missing.
  o.lpips_weights(golden + "metrics.safetensors");
  try {
    evaluate_video_prediction(*model, c, o);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("features.0.weight"), std::string::npos) << e.what();
  }
}

TEST_F(VideoPrediction, OnlyAModelWithPathwayOneReadsTheHistory) {
  VideoPredictionOptions o;
  o.chunks({1}).windows_per_demo(2).seed(3);
  for (const std::string variant : {"none", "pathway2", "full"}) {
    SCOPED_TRACE(variant);
    core::seed_everything(0);
    train::Stage1Model model(tiny_config("unet", variant));
    auto encoder = backbone::make_frame_encoder(tiny_config("unet", variant));
    PredictionClips c = prediction_clips(encode_heldout({file_}, model->autoencoder, *encoder),
        model->backbone->video_shape(), o);
    const double base = evaluate_video_prediction(*model, c, o).rows.back().latent_mse;
    // Another episode's history in every clip.
    std::swap(c.histories[0], c.histories[3]);
    std::swap(c.histories[1], c.histories[2]);
    const double swapped = evaluate_video_prediction(*model, c, o).rows.back().latent_mse;
    if (variant == "full") EXPECT_NE(base, swapped);
    else EXPECT_EQ(base, swapped);
  }
}

// Checkpoints are compared on one set of clips: one with the same weights gives the same scores, one with another
// autoencoder is refused (the clips' latents would mean something else to it).
TEST_F(VideoPrediction, ComparesCheckpointsOnlyWithTheSameAutoencoder) {
  auto save = [&](const std::string& name, uint64_t seed) {
    core::seed_everything(seed);
    const core::Config c = tiny_config("unet", "full");
    train::Stage1Model model(c);
    core::CheckpointInfo info;
    info.config_toml = c.to_toml();
    const std::string path = dir_.file(name);
    core::save_checkpoint(path, *model, nullptr, info);
    return path;
  };
  const std::string a = save("a.safetensors", 0), b = save("b.safetensors", 1);
  VideoPredictionOptions o;
  o.chunks({1}).windows_per_demo(1);
  const VideoEvaluation e = compare_video_prediction({a, a}, {file_}, o);
  const Table& t = e.prediction;
  ASSERT_EQ(t.rows.size(), 6u);  // 2 checkpoints × (slide_down, slide_right, all)
  for (size_t i = 4; i < t.rows[0].size(); ++i) EXPECT_EQ(t.rows[0][i].value, t.rows[3][i].value) << t.columns[i];
  // The synthetic tasks are not in the registry: no completion step, so no stop-ratio table.
  EXPECT_FALSE(e.stop_ratio);
  EXPECT_THROW(compare_video_prediction({a, b}, {file_}, o), Error);
}

}  // namespace
}  // namespace mvam::eval
