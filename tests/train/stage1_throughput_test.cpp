// Stage 1 throughput of the small preset on this machine (the figure bench/README.md reports): samples/s of the
// memoryless and the memory (variant full) phase, FLOPs per step from the profiler, and the share of the
// ~140 GFLOP/s OpenBLAS sgemm peak. Synthetic 300-frame demos stand in for membench (speed does not depend on
// the pixels; history length does, and 300 frames is a mid-length membench episode).
#include <cstdio>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/train/embed.h"
#include "memoryvam/train/stage1.h"
#include "support/fixture.h"
#include "train/synthetic_data.h"

namespace mvam::train {
namespace {

TEST(TrainStage1Slow, SmallPresetThroughput) {
  mvam::test::TempDir dir;
  const std::vector<std::string> files = {dir.file("a.hdf5"), dir.file("b.hdf5")};
  mvam::test::write_synthetic_dataset(files[0], 0, 2, 300);
  mvam::test::write_synthetic_dataset(files[1], 1, 2, 300);
  core::Config cfg = core::Config::load_preset("small");
  for (const auto& f : files) embed_dataset(cfg, f);
  // An untrained autoencoder gives latents of the right shape; throughput does not depend on their values.
  backbone::ImageAutoencoder ae(backbone::ImageAutoencoderOptions::from(cfg));
  ae->eval();
  const int64_t steps = 6;
  for (const std::string variant : {"none", "full"}) {
    core::Config c = cfg;
    c.set("run.variant=\"" + variant + "\"");
    TrainingDataOptions dopt;
    dopt.embeddings = variant != "none";
    TrainingData data = TrainingData::load(files, dopt, &ae);
    core::seed_everything(0);
    Stage1Model model(c);
    Stage1Options so = Stage1Options::from(c);
    Stage1Task task(model, data, so, 0);
    TrainerOptions t;
    t.run_dir = dir.file("run_" + variant);
    t.max_steps = steps;
    t.checkpoint_every = 0;
    t.optimizer = so.optimizer;
    TrainSummary s = run_training(task, t, c);
    // Rates over all steps of the run (the first step's one-time allocation costs included).
    StepFlops f = task.count_step_flops(0);
    const double steps_per_s = static_cast<double>(s.losses.size()) / s.seconds;
    const double gflops = f.step * steps_per_s / 1e9;
    std::printf("[stage1 small, variant %s] batch %lld: %.2f samples/s, %.3f s/step, %.2f GFLOP/step "
                "(forward %.2f, feature pass %.2f), %.2f GFLOP/s = %.1f%% of 140 GFLOP/s, %lld parameters\n",
                variant.c_str(), static_cast<long long>(so.batch_size), s.samples_per_second, 1.0 / steps_per_s,
                f.step / 1e9, f.forward / 1e9, f.feature_pass / 1e9, gflops, 100.0 * gflops / 140.0,
                static_cast<long long>(core::count_parameters(*model, true)));
    EXPECT_GT(f.forward, 0.0);
    EXPECT_GT(s.samples_per_second, 0.0);
    EXPECT_LT(gflops, 140.0 * 2);  // a share above 200% of peak would mean the FLOP count is wrong
  }
}

}  // namespace
}  // namespace mvam::train
