#pragma once
// `memoryvam train autoencoder`: trains the KL image autoencoder (backbone::ImageAutoencoder) on dataset frames
// at its image_size (64×64), calibrates its latent scale, and saves it; it stays frozen afterwards (Stage 1 and
// Stage 2 load it and never update it).
//
//   auto r = mvam::train::run_autoencoder_training(cfg, {"data/bowl_x3.hdf5"}, "runs/ae", {});
//   // r.weights_path = runs/ae/autoencoder.safetensors (core::save_module of the autoencoder)
#include <cstdint>
#include <string>
#include <vector>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/core/config.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/trainer.h"

namespace mvam::train {

/// [train] keys of the autoencoder run.
struct AutoencoderTrainOptions {
  int64_t batch_size = 32;
  int64_t max_steps = 1000;
  int64_t frame_every = 4;        ///< use every n-th frame of every demo
  int64_t max_demos_per_file = 0; ///< 0 = all
  int64_t checkpoint_every = 200;
  int64_t keep_every = 0;         ///< checkpoints at multiples of this step are never deleted (0: none)
  int64_t log_every = 20;
  int64_t calibration_frames = 512;
  OptimizerOptions optimizer;     ///< train.ae_lr, ... (lr 1e-3 by default, no weight decay)
  /// Reads train.ae_batch_size, ae_max_steps, ae_checkpoint_every, ae_keep_every, ae_log_every (train/loop_options.h),
  /// ae_frame_every, ae_max_demos_per_file, ae_lr.
  static AutoencoderTrainOptions from(const core::Config& cfg);
};

/// Autoencoder training over a fixed uint8 frame set [N, S, S, 3]; batches are drawn per step from (seed, step).
class AutoencoderTask : public TrainTask {
 public:
  AutoencoderTask(backbone::ImageAutoencoder model, at::Tensor frames, int64_t batch_size, uint64_t seed);
  torch::nn::Module& module() override { return *model_; }
  std::vector<ParamGroup> param_groups() override;
  StepOutput compute_loss(int64_t step) override;
  backbone::ImageAutoencoder& model() { return model_; }

 private:
  backbone::ImageAutoencoder model_;
  at::Tensor frames_;
  int64_t batch_size_;
  uint64_t seed_;
};

struct AutoencoderResult {
  std::string weights_path;  ///< <out>/autoencoder.safetensors
  TrainSummary summary;
  double latent_scale = 1.0;
  double eval_recon_mse = 0.0;  ///< mean per-pixel MSE ([-1, 1] units) on up to calibration_frames frames
};

AutoencoderResult run_autoencoder_training(const core::Config& cfg, const std::vector<std::string>& files,
                                           const std::string& out_dir, const RunBudget& budget);

}  // namespace mvam::train
