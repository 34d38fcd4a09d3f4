// The stop ratio on generated video on the tiny preset: which demonstrations become clips and where they are cut,
// the ratio against a by-hand rollout, determinism, and that only a model with Pathway 1 reads the history.
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/eval/generated_stop_ratio.h"
#include "memoryvam/eval/stop_ratio_table.h"
#include "memoryvam/sim/task.h"
#include "memoryvam/train/training_data.h"
#include "support/fixture.h"
#include "support/temp_dir.h"
#include "train/synthetic_data.h"

namespace mvam::eval {
namespace {

using mvam::test::tiny_config;

// A synthetic demonstration relabelled as bowl_plate (goal length 1): its subgoal counts after step T / 2 + 1, so
// t* = T / 2 + 2.
data::Episode completed_demo(int demo, int64_t length, bool success = true) {
  data::Episode e = test::synthetic_episode(demo % 2, demo, length);
  e.task = "bowl_plate";
  e.instruction = sim::find_task("bowl_plate").instruction;
  e.success = success;
  return e;
}

metrics::StopRatioOptions windows(int64_t pre, int64_t post) {
  return metrics::StopRatioOptions().w_pre(pre).w_post(post).size(16);
}

class GeneratedStopRatio : public ::testing::Test {
 protected:
  void SetUp() override {
    file_ = dir_.file("heldout.hdf5");
    // t* = 10, 8 and (failed) none.
    data::write_dataset(file_, {completed_demo(0, 16), completed_demo(1, 12), completed_demo(2, 14, false)});
  }
  test::TempDir dir_;
  std::string file_;
};

TEST_F(GeneratedStopRatio, ClipsAreTheCompletedDemosCutAtTStar) {
  core::seed_everything(0);
  train::Stage1Model model(tiny_config("unet", "full"));
  const backbone::VideoShape vs = model->backbone->video_shape();  // tiny: r = 2, H_v = 2
  auto encoder = backbone::make_frame_encoder(tiny_config("unet", "full"));
  const auto o = windows(6, 5);
  StopClips c = stop_clips(encode_heldout({file_}, model->autoencoder, *encoder), vs, metrics::stop_windows(o));
  ASSERT_EQ(c.size(), 2);  // the failed demo has no t*
  EXPECT_EQ(c.t_star, (std::vector<int64_t>{10, 8}));
  // t0 = max(r − 1, t* − w_pre) = 4 and 2.
  EXPECT_EQ(c.before_frames, (std::vector<int64_t>{6, 6}));
  EXPECT_EQ(c.after_frames, 5);
  EXPECT_EQ(c.before_histories[0].size(0), 5);
  EXPECT_EQ(c.after_histories[0].size(0), 11);
  EXPECT_EQ(c.after_histories[1].size(0), 9);
  const data::Episode ep = data::read_dataset(file_)[0];
  torch::NoGradGuard g;
  const at::Tensor z = model->autoencoder->to_latents(train::frames_for_autoencoder(ep.agentview_rgb, 64));
  EXPECT_TRUE(test::all_close(c.before_context[0], z.narrow(0, 3, 2), 1e-5));  // frames 3, 4
  EXPECT_TRUE(test::all_close(c.after_context[0], z.narrow(0, 9, 2), 1e-5));   // frames 9, 10
  // Near the start the window is clipped at r − 1 = 1: t* = 8, w_pre = 12 gives t0 = 1.
  c = stop_clips(encode_heldout({file_}, model->autoencoder, *encoder), vs, metrics::stop_windows(windows(12, 5)));
  EXPECT_EQ(c.before_frames, (std::vector<int64_t>{9, 7}));
  // Data without a completed demonstration gives no clips (the caller says the table is skipped).
  const std::string failed = dir_.file("failed.hdf5");
  data::write_dataset(failed, {completed_demo(2, 14, false)});
  EXPECT_EQ(stop_clips(encode_heldout({failed}, model->autoencoder, *encoder), vs, metrics::stop_windows(o)).size(), 0);
}

TEST_F(GeneratedStopRatio, RatioIsTheMotionOfTheTwoRolloutsByHand) {
  core::seed_everything(0);
  train::Stage1Model model(tiny_config("unet", "full"));
  auto encoder = backbone::make_frame_encoder(tiny_config("unet", "full"));
  const auto o = windows(4, 3);
  const StopClips c = stop_clips(encode_heldout({file_}, model->autoencoder, *encoder),
      model->backbone->video_shape(), metrics::stop_windows(o));
  VideoPredictionOptions sampling;
  sampling.batch_size(2).seed(5);
  const GeneratedStopResult r = generated_stop_ratios(*model, c, o, sampling);
  EXPECT_TRUE(r.memory);
  ASSERT_EQ(r.ratios.size(), 2u);
  EXPECT_EQ(r.tasks[1], "bowl_plate");

  // By hand for clip 1 (t* = 8, t0 = 4): 2 chunks of H_v = 2 cover the 4 frames before and the 3 after.
  torch::NoGradGuard g;
  // Clip 1's video: its decoded last context frame, then its first n generated frames (the batch is both clips).
  auto video_of_clip1 = [&](const at::Tensor& context, const std::vector<at::Tensor>& histories, int64_t n) {
    const at::Tensor pred = predict_clips(*model, context, c.instructions, histories, /*chunks=*/2, /*num_steps=*/0,
                                          /*seed=*/5);
    const at::Tensor z = at::cat({context[1][1].unsqueeze(0), pred[1].narrow(0, 0, n)}, 0);
    return model->autoencoder->from_latents(z).add(1).mul(127.5).permute({0, 2, 3, 1});
  };
  const auto expected = metrics::stop_ratio_split(video_of_clip1(c.before_context, c.before_histories, 4),
                                                  video_of_clip1(c.after_context, c.after_histories, 3), o);
  EXPECT_NEAR(r.ratios[1].ratio, expected.ratio, 1e-9);
  EXPECT_NEAR(r.ratios[1].motion_post, expected.motion_post, 1e-12);
  EXPECT_EQ(r.ratios[1].pre_count, 4);
  EXPECT_EQ(r.ratios[1].post_count, 3);
  EXPECT_GT(r.ratios[1].motion_pre, 0.0);
  // Deterministic for a seed.
  EXPECT_EQ(generated_stop_ratios(*model, c, o, sampling).ratios[0].ratio, r.ratios[0].ratio);
}

TEST_F(GeneratedStopRatio, OnlyAModelWithPathwayOneReadsTheHistory) {
  const auto o = windows(4, 3);
  VideoPredictionOptions sampling;
  sampling.seed(3);
  for (const std::string variant : {"none", "full"}) {
    SCOPED_TRACE(variant);
    core::seed_everything(0);
    train::Stage1Model model(tiny_config("unet", variant));
    auto encoder = backbone::make_frame_encoder(tiny_config("unet", variant));
    StopClips c = stop_clips(encode_heldout({file_}, model->autoencoder, *encoder),
        model->backbone->video_shape(), metrics::stop_windows(o));
    const double base = generated_stop_ratios(*model, c, o, sampling).ratios[0].motion_post;
    c.after_histories[0] = c.after_histories[1];  // another episode's history
    const double swapped = generated_stop_ratios(*model, c, o, sampling).ratios[0].motion_post;
    if (variant == "full") EXPECT_NE(base, swapped);
    else EXPECT_EQ(base, swapped);
  }
}

// eval-video's Table 3c: one row per checkpoint over the completed demos, windows from the checkpoint's config.
TEST_F(GeneratedStopRatio, EvalVideoAddsTable3cPerCheckpoint) {
  core::seed_everything(0);
  const core::Config cfg = tiny_config("unet", "full");
  train::Stage1Model model(cfg);
  core::CheckpointInfo info;
  info.config_toml = cfg.to_toml();
  const std::string ckpt = dir_.file("s1.safetensors");
  core::save_checkpoint(ckpt, *model, nullptr, info);
  VideoPredictionOptions o;
  o.chunks({1}).windows_per_demo(1);
  const VideoEvaluation e = compare_video_prediction({ckpt, ckpt}, {file_}, o);
  ASSERT_TRUE(e.stop_ratio);
  EXPECT_EQ(e.stop_ratio->title, kGeneratedStopRatioTitle);
  ASSERT_EQ(e.stop_ratio->rows.size(), 2u);
  EXPECT_EQ(e.stop_ratio->rows[0][1].value, 2.0);  // two completed demos
  EXPECT_EQ(e.stop_ratio->rows[0][2].value, e.stop_ratio->rows[1][2].value);
  const std::string notes = fmt::format("{}", fmt::join(e.stop_ratio->notes, "\n"));
  EXPECT_NE(notes.find("control rate 10 Hz: w_pre = 24, w_post = 36"), std::string::npos) << notes;
  // --no-stop-ratio leaves it out.
  o.stop_ratio(false);
  EXPECT_FALSE(compare_video_prediction({ckpt}, {file_}, o).stop_ratio);
}

}  // namespace
}  // namespace mvam::eval
