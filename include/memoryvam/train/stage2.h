#pragma once
// Stage 2 (paper Sec. 3.6, Appendix B.4): the video backbone is frozen (Pathway 1 still active: its memory
// K/V projections keep training), and the Recap Compressor, the injection projections, the Cue Gate, the Video
// Former and the action head (or the DiT's action transformer) learn from the action loss plus the Cue Gate loss:
//
//   L = L_action + λ_eos · L_eos
//
// Actions and proprio are normalised with the dataset's statistics, which are stored in the model's
// normalizer buffers (and so in every checkpoint); the instruction vocabulary is written to policy.instructions,
// so policy::Policy::load(final checkpoint) serves the trained policy directly.
//
//   auto r = mvam::train::run_stage2(cfg, files, "runs/s1/memory/checkpoints/step_00001000.safetensors",
//                                    "runs/s2_full", {});
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "memoryvam/core/config.h"
#include "memoryvam/policy/policy_model.h"
#include "memoryvam/train/feature_cache.h"
#include "memoryvam/train/optimizer.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/trainer.h"
#include "memoryvam/train/training_data.h"

namespace mvam::train {

/// [stage2] plus the shared constants it reads.
struct Stage2Options {
  int64_t batch_size = 16;
  int64_t max_steps = 1000;
  int64_t checkpoint_every = 100;
  int64_t keep_every = 0;  ///< checkpoints at multiples of this step are never deleted (0: none)
  int64_t log_every = 10;
  double lambda_eos = 0.1;   ///< cue_gate.lambda
  double sigma_clip = 0.1;   ///< history.sigma_clip
  int64_t frame_stride = 1;  ///< policy.frame_stride
  /// Every probe_every steps (0: never), sample action chunks for a fixed set of probe_windows training windows
  /// and log their mean |â − a| in normalised units ("probe_action_err") next to that of always predicting the
  /// dataset's mean action ("probe_mean_action_err"). The diffusion loss alone does not show whether the decoder
  /// uses its conditioning; this does. Must be a multiple of log_every.
  int64_t probe_every = 0;
  int64_t probe_windows = 32;
  /// Noise draws per window in the action loss: each window's chunk is noised noise_samples times against the
  /// same backbone features, so the decoder sees batch_size·noise_samples (σ, ε) pairs for one backbone pass
  /// (the frozen backbone is most of a step's cost; docs/training.md).
  int64_t noise_samples = 1;
  /// Compute the frozen backbone's features of every window once (train/feature_cache.h) when the backbone does
  /// not read the memory (none, pathway2), instead of every step; up to feature_cache_gb of memory, and only when
  /// the run draws at least cache_min_draws times as many windows as there are (feature_cache_pays).
  bool cache_features = true;
  double feature_cache_gb = 8.0;
  double cache_min_draws = 1.0;
  OptimizerOptions optimizer;  ///< lr 1e-4 in the paper preset
  static Stage2Options from(const core::Config& cfg);
  void validate() const;
};

/// Freezes every parameter of `module` not in `trainable` (requires_grad = false) and returns one "base" group
/// with the rest. Throws mvam::Error when `trainable` holds a tensor that is not a parameter of `module`.
std::vector<ParamGroup> freeze_all_except(torch::nn::Module& module, const std::vector<at::Tensor>& trainable);

/// Stage 2 as a TrainTask.
class Stage2Task : public TrainTask {
 public:
  Stage2Task(policy::PolicyModel model, const TrainingData& data, Stage2Options options, uint64_t seed);
  torch::nn::Module& module() override { return *model_; }
  std::vector<ParamGroup> param_groups() override;
  StepOutput compute_loss(int64_t step) override;
  std::string state_json() const override;
  policy::PolicyModel& model() { return model_; }
  /// The probe (see Stage2Options::probe_every): {"probe_action_err", "probe_mean_action_err"}.
  std::map<std::string, double> probe();
  /// True when the frozen backbone's features come from the feature cache.
  bool features_cached() const { return cache_.has_value(); }

 private:
  policy::PolicyModel model_;
  const TrainingData& data_;
  Stage2Options options_;
  data::WindowSampler sampler_;
  backbone::TextEncoding text_;
  /// The model's device (run.device): batches move there each step.
  c10::Device device_{c10::kCPU};
  uint64_t seed_;
  std::vector<data::Window> probe_windows_;
  std::optional<FeatureCache> cache_;

  // The backbone features of `windows` (batch pb): from the cache, or one forward with their per-window noise.
  backbone::BackboneFeatures features(const std::vector<data::Window>& windows, const policy::PolicyBatch& pb);
};

/// Writes the dataset's action / proprio statistics into the model's normalizer.
void set_normalizer(policy::PolicyModelImpl& model, const TrainingData& data);

/// A Stage 1 checkpoint file is returned as is; a Stage 1 run folder gives its newest checkpoint of the phase the
/// variant needs: <dir>/memoryless for the history-agnostic backbones, run.variant = "none" and "pathway2" (paper
/// §4.5), else <dir>/memory. Throws mvam::Error when there is none.
std::string resolve_stage1_checkpoint(const std::string& path, const core::Config& cfg);

/// Builds the PolicyModel of `cfg`'s variant, warm-starts it from the Stage 1 checkpoint (autoencoder, backbone,
/// and with memory recap / cue_gate), sets the normaliser and vocabulary, and trains. Resumes from out_dir's own
/// newest checkpoint when there is one.
TrainSummary run_stage2(const core::Config& cfg, const std::vector<std::string>& files,
                        const std::string& stage1_checkpoint, const std::string& out_dir, const RunBudget& budget);
/// The same on data already loaded; its latents must come from the autoencoder in the Stage 1 checkpoint.
TrainSummary run_stage2(const core::Config& cfg, const TrainingData& data, const std::string& stage1_checkpoint,
                        const std::string& out_dir, const RunBudget& budget);

}  // namespace mvam::train
