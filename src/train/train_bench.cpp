#include "memoryvam/train/train_bench.h"

#include <ATen/Parallel.h>

#include <algorithm>

#include <spdlog/spdlog.h>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/policy/policy_model.h"
#include "memoryvam/train/embed.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/stage2.h"
#include "memoryvam/train/training_data.h"

namespace mvam::train {

void TrainBenchOptions::validate() const {
  for (const auto& s : stages)
    if (s != "stage1" && s != "stage2") throw Error("bench train: unknown stage '" + s + "' (stage1, stage2)");
  for (const auto& v : variants)
    if (v != "none" && v != "pathway1" && v != "pathway2" && v != "full")
      throw Error("bench train: unknown variant '" + v + "' (none, pathway1, pathway2, full)");
  for (int64_t t : threads)
    if (t < 1) throw Error("bench train: thread counts must be >= 1, got " + std::to_string(t));
  if (stages.empty() || variants.empty() || threads.empty()) throw Error("bench train: nothing to measure");
  if (steps < 1 || warmup < 0) throw Error("bench train: --steps must be >= 1 and --warmup >= 0");
}

namespace {

StepProfile profile_stage(const std::string& stage, const core::Config& cfg, const TrainingData& data,
                          const TrainBenchOptions& o) {
  core::seed_everything(0);
  if (stage == "stage1") {
    Stage1Model model(cfg);
    model->to(core::device_from_config(cfg));
    const Stage1Options so = Stage1Options::from(cfg);
    Stage1Task task(model, data, so, 0);
    GroupedOptimizer opt(task.param_groups(), so.optimizer);
    return profile_steps(task, opt, o.steps, o.warmup);
  }
  policy::PolicyModel model(cfg);
  model->to(core::device_from_config(cfg));
  const Stage2Options so = Stage2Options::from(cfg);
  Stage2Task task(model, data, so, 0);
  GroupedOptimizer opt(task.param_groups(), so.optimizer);
  return profile_steps(task, opt, o.steps, o.warmup);
}

}  // namespace

std::vector<TrainBenchRow> bench_training(const core::Config& cfg, const std::vector<std::string>& files,
                                          const TrainBenchOptions& o) {
  o.validate();
  if (files.empty()) throw Error("bench train: give at least one dataset");
  const bool any_memory = std::any_of(o.variants.begin(), o.variants.end(), [](const auto& v) { return v != "none"; });
  if (any_memory)
    for (const auto& f : files) embed_dataset(cfg, f);
  backbone::ImageAutoencoder ae(backbone::ImageAutoencoderOptions::from(cfg));
  ae->eval();
  const int previous_threads = at::get_num_threads();
  std::vector<TrainBenchRow> rows;
  try {
    for (const auto& variant : o.variants) {
      core::Config c = cfg;
      c.set("run.variant=\"" + variant + "\"");
      TrainingDataOptions dopt;
      dopt.embeddings = variant != "none";
      const TrainingData data = TrainingData::load(files, dopt, &ae);
      for (int64_t threads : o.threads) {
        at::set_num_threads(static_cast<int>(threads));
        for (const auto& stage : o.stages) {
          spdlog::info("bench train: {} {} with {} intra-op thread(s)", stage, variant, threads);
          rows.push_back({stage, variant, threads, profile_stage(stage, c, data, o)});
        }
      }
    }
  } catch (...) {
    at::set_num_threads(previous_threads);
    throw;
  }
  at::set_num_threads(previous_threads);
  return rows;
}

}  // namespace mvam::train
