#include "memoryvam/train/autoencoder_trainer.h"

#include <filesystem>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/train/loop_options.h"
#include "memoryvam/train/training_data.h"

namespace mvam::train {

AutoencoderTrainOptions AutoencoderTrainOptions::from(const core::Config& cfg) {
  AutoencoderTrainOptions o;
  read_loop_options(cfg, "train.ae_", o);
  o.frame_every = cfg.get_or<int64_t>("train.ae_frame_every", o.frame_every);
  o.max_demos_per_file = cfg.get_or<int64_t>("train.ae_max_demos_per_file", o.max_demos_per_file);
  o.optimizer.lr(cfg.get_or<double>("train.ae_lr", 1e-3)).weight_decay(0.0);
  o.optimizer.validate();
  if (o.frame_every < 1) throw Error("train.ae_frame_every must be >= 1");
  return o;
}

AutoencoderTask::AutoencoderTask(backbone::ImageAutoencoder model, at::Tensor frames, int64_t batch_size, uint64_t seed)
    : model_(std::move(model)), frames_(std::move(frames)), batch_size_(batch_size), seed_(seed) {
  if (frames_.dim() != 4 || frames_.size(0) == 0 || frames_.scalar_type() != at::kByte)
    throw Error("AutoencoderTask: frames must be a non-empty uint8 [N, S, S, 3] tensor");
}

std::vector<ParamGroup> AutoencoderTask::param_groups() { return group_parameters(*model_, {}); }

StepOutput AutoencoderTask::compute_loss(int64_t step) {
  // The batch is a function of (seed, step), so a resumed run trains on the same frames.
  auto gen = at::detail::createCPUGenerator(core::derive_seed(seed_, "ae/" + std::to_string(step)));
  // A data-parallel rank keeps its rows of the global batch's frames (core/batch_shard.h).
  const core::BatchShard& shard = core::current_batch_shard();
  at::Tensor idx = at::randint(frames_.size(0), {batch_size_ * shard.count}, gen, at::TensorOptions().dtype(at::kLong))
                       .narrow(0, shard.index * batch_size_, batch_size_);
  at::Tensor x = frames_for_autoencoder(frames_.index_select(0, idx), model_->options.image_size())
                     .to(model_->parameters().front().device());
  backbone::AutoencoderLoss l = model_->loss(x, /*sample_posterior=*/true);
  StepOutput out;
  out.loss = l.loss;
  out.metrics["recon"] = l.recon.item<double>();
  out.metrics["kl"] = l.kl.item<double>();
  out.samples = batch_size_;
  return out;
}

AutoencoderResult run_autoencoder_training(const core::Config& cfg, const std::vector<std::string>& files,
                                           const std::string& out_dir, const RunBudget& budget) {
  AutoencoderTrainOptions o = AutoencoderTrainOptions::from(cfg);
  if (budget.max_steps > 0) o.max_steps = budget.max_steps;
  const uint64_t seed = core::derive_seed(static_cast<uint64_t>(cfg.get_or<int64_t>("run.seed", 0)), "autoencoder");
  const c10::Device device = core::device_from_config(cfg);  // a GPU that is not there fails here, by name
  core::precision_from_config(cfg);
  core::seed_everything(seed);
  backbone::ImageAutoencoder ae(backbone::ImageAutoencoderOptions::from(cfg));
  ae->to(device);
  at::Tensor frames = TrainingData::load_frames(files, ae->options.image_size(), o.frame_every, o.max_demos_per_file);
  spdlog::info("autoencoder: {} training frames at {}x{}", frames.size(0), frames.size(1), frames.size(2));

  AutoencoderTask task(ae, frames, o.batch_size, seed);
  AutoencoderResult r;
  r.summary = run_training(task, trainer_options(o, out_dir, o.max_steps, budget.minutes, "autoencoder", budget.group), cfg);

  // Freeze: calibrate the latent scale on a fixed subset, measure reconstruction, save the weights.
  ae->eval();
  torch::NoGradGuard no_grad;
  const int64_t n = std::min<int64_t>(o.calibration_frames, frames.size(0));
  at::Tensor idx = at::linspace(0, static_cast<double>(frames.size(0) - 1), n).round().to(at::kLong);
  at::Tensor x = frames_for_autoencoder(frames.index_select(0, idx), ae->options.image_size()).to(device);
  r.latent_scale = ae->calibrate_latent_scale(x);
  r.eval_recon_mse = (ae->from_latents(ae->to_latents(x)) - x).pow(2).mean().item<double>();
  r.weights_path = (std::filesystem::path(out_dir) / "autoencoder.safetensors").string();
  if (!budget.group || budget.group->rank() == 0)
    core::save_module(*ae, r.weights_path,
                      {{"steps", std::to_string(r.summary.end_step)}, {"recon_mse", std::to_string(r.eval_recon_mse)}});
  if (budget.group) budget.group->barrier();  // the file is on disk before any rank returns its path
  spdlog::info("autoencoder: saved {} (latent scale {:.4f}, reconstruction MSE {:.5f})", r.weights_path,
               r.latent_scale, r.eval_recon_mse);
  return r;
}

}  // namespace mvam::train
