#pragma once
// Stage 1 (paper Sec. 3.5, Appendix B.1): the video backbone learns to predict H_v future latent frames from r
// context frames and the instruction, while the memory learns to summarise the episode:
//
//   L = L_video + λ_recon · L_recon + λ_eos · L_eos          (λ_recon = recon.lambda, λ_eos = cue_gate.lambda)
//
// with history noise σ_clip (history.sigma_clip) on the embeddings the Recap Compressor reads, and the memory
// parameters (recap, recon, cue_gate, the backbone's Pathway 1 projections) at m_mem = memory_lr_mult × the base
// lr, and the backbone's other weights at the base lr: all of them, or with stage1.trainable = "attention" (the
// paper's Stage 1) only its attention projections, the rest frozen. Two phases, each its own resumable run folder:
//   <out>/memoryless   run.variant = "none": video loss only, `memoryless_steps` steps
//   <out>/memory       the preset's variant, warm-started from the memoryless run's last checkpoint (matching
//                      weights loaded, new memory weights freshly initialised, UNet memory K/V copied from text K/V)
//
//   auto r = mvam::train::run_stage1(cfg, {"data/bowl_x3.hdf5"}, "runs/ae/autoencoder.safetensors", "runs/s1", {});
//
// Checkpoint submodule names match policy::PolicyModel (autoencoder, backbone, recap, cue_gate) plus recon, so
// Stage 2 warm-starts a PolicyModel from r.final_checkpoint.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/backbone/text_encoder.h"
#include "memoryvam/backbone/video_backbone.h"
#include "memoryvam/core/config.h"
#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/memory/recap_compressor.h"
#include "memoryvam/memory/recon_decoder.h"
#include "memoryvam/train/optimizer.h"
#include "memoryvam/train/trainer.h"
#include "memoryvam/train/training_data.h"

namespace mvam::train {

/// Limits a command line may impose on one invocation (0 / negative = the preset's value / no limit).
struct RunBudget {
  int64_t max_steps = 0;
  double minutes = 0.0;
  /// Count the FLOPs of one training step of each phase (core/op_census.h) and report them.
  bool count_flops = false;
  /// The ranks of a data-parallel run (null: this process alone); batch sizes are per rank.
  std::shared_ptr<dist::ProcessGroup> group;
};

/// FLOPs of one Stage 1 training step, from the profiler's count of one forward: step ≈ 3 × (forward without the
/// Cue Gate's feature pass) + the feature pass (it runs without gradient).
struct StepFlops {
  double forward = 0.0;       ///< everything compute_loss runs
  double feature_pass = 0.0;  ///< of which the no-grad feature extraction for the Cue Gate
  double step = 0.0;
};

/// Which backbone weights Stage 1 trains (stage1.trainable). kAll: every one (tiny, small: their backbones start
/// from scratch). kAttention: only the attention layers' projections (q, k, v, out of the spatial / self, temporal
/// and cross attention; the paper's Stage 1 on a pretrained backbone). The memory and Pathway 1 are trained either
/// way; the autoencoder never.
enum class Stage1Trainable { kAll, kAttention };
/// Parses "all" / "attention"; throws mvam::Error naming stage1.trainable otherwise.
Stage1Trainable parse_stage1_trainable(const std::string& name);

/// [stage1] plus the shared constants it reads from other sections.
struct Stage1Options {
  int64_t batch_size = 8;
  int64_t max_steps = 1000;         ///< steps of the memory phase
  int64_t memoryless_steps = 500;   ///< steps of the memoryless phase (0: skip it, train with memory from scratch)
  int64_t checkpoint_every = 100;
  int64_t keep_every = 0;           ///< checkpoints at multiples of this step are never deleted (0: none)
  int64_t log_every = 10;
  double memory_lr_mult = 10.0;     ///< m_mem
  Stage1Trainable trainable = Stage1Trainable::kAll;  ///< stage1.trainable
  double lambda_recon = 1.0;        ///< recon.lambda
  double lambda_eos = 0.1;          ///< cue_gate.lambda
  double sigma_clip = 0.1;          ///< history.sigma_clip
  int64_t frame_stride = 1;         ///< policy.frame_stride (context and future frames)
  OptimizerOptions optimizer;
  static Stage1Options from(const core::Config& cfg);
  void validate() const;
};

/// Everything Stage 1 trains or reads, as one module (the frozen autoencoder included, so its checkpoint is
/// self-contained).
class Stage1ModelImpl : public torch::nn::Module {
 public:
  /// Builds the parts the preset's run.variant needs (recap / recon / cue_gate only with memory; ahead, too, when
  /// recon.ahead > 0).
  explicit Stage1ModelImpl(const core::Config& cfg);
  /// Name prefixes of the memory group (m_mem): recap., recon., ahead., cue_gate. and the backbone's Pathway 1 weights;
  /// with kAttention the base group holds only attention_parameter_names() and the other backbone weights freeze.
  GroupRules group_rules(double memory_lr_mult, Stage1Trainable trainable = Stage1Trainable::kAll) const;
  /// The backbone's attention projections ("backbone.…"): every parameter of an nn::Attention or
  /// DecoupledCrossAttention module, except the Pathway 1 memory K/V (memory group).
  std::vector<std::string> attention_parameter_names() const;

  memory::MemoryConfig memory_config;
  std::shared_ptr<backbone::TextEncoder> text_encoder;
  backbone::ImageAutoencoder autoencoder{nullptr};
  std::shared_ptr<backbone::VideoBackbone> backbone;
  memory::RecapCompressor recap{nullptr};
  memory::ReconDecoder recon{nullptr};
  /// The look-ahead decoder (recon.ahead > 0): Δ̂ = ahead(G, x_t) ≈ x_{t+K} − x_t. Stage 1 only: a policy has none.
  memory::ReconDecoder ahead{nullptr};
  memory::CueGate cue_gate{nullptr};
};
TORCH_MODULE(Stage1Model);

/// The loss terms of one batch (scalars; recon / eos undefined without memory, ahead without recon.ahead).
struct Stage1Loss {
  at::Tensor loss, video, video_mse, recon, ahead, eos;
};

/// Computes the Stage 1 loss. text: the batch's rows of the encoded instructions. `seed` seeds the feature
/// extraction noise of the Cue Gate's input; history noise and diffusion noise come from the default generator.
Stage1Loss stage1_loss(Stage1ModelImpl& model, const WindowBatch& batch, const backbone::TextEncoding& text,
                       const Stage1Options& options, uint64_t seed);

/// Stage 1 as a TrainTask over a TrainingData set.
class Stage1Task : public TrainTask {
 public:
  Stage1Task(Stage1Model model, const TrainingData& data, Stage1Options options, uint64_t seed);
  torch::nn::Module& module() override { return *model_; }
  std::vector<ParamGroup> param_groups() override;
  StepOutput compute_loss(int64_t step) override;
  std::string state_json() const override;
  /// Counts the FLOPs of the step `step` (does not train).
  StepFlops count_step_flops(int64_t step);
  const data::WindowSampler& sampler() const { return sampler_; }
  Stage1Model& model() { return model_; }

 private:
  Stage1Model model_;
  const TrainingData& data_;
  Stage1Options options_;
  data::WindowSampler sampler_;
  backbone::TextEncoding text_;
  /// The model's device (run.device): batches move there each step.
  c10::Device device_{c10::kCPU};
  uint64_t seed_;
};

/// Sampler geometry of a model: context r and future H_v from the backbone, stride, w_eos, seed.
data::WindowOptions window_options(const Stage1ModelImpl& model, int64_t frame_stride, uint64_t seed);

struct Stage1Result {
  std::string memoryless_checkpoint;  ///< "" when the memoryless phase was skipped
  std::string final_checkpoint;       ///< the memory phase's (or, for variant "none", the memoryless phase's)
  TrainSummary memoryless, memory;
  /// With RunBudget::count_flops: FLOPs of one step of each phase (0 when not counted / phase not run).
  StepFlops memoryless_flops, memory_flops;
};

/// Loads the data (latents through the autoencoder at `autoencoder_path`, embeddings from the caches) and
/// runs both phases under `out_dir`. Each phase resumes from its own newest checkpoint when there is one.
/// budget.max_steps caps the memory phase's steps, budget.minutes the whole invocation.
Stage1Result run_stage1(const core::Config& cfg, const std::vector<std::string>& files,
                        const std::string& autoencoder_path, const std::string& out_dir, const RunBudget& budget);
/// The same on data already loaded (latents from the autoencoder at `autoencoder_path`; embeddings required
/// for a memory variant), so that a pipeline loads its datasets once for every training run.
Stage1Result run_stage1(const core::Config& cfg, const TrainingData& data, const std::string& autoencoder_path,
                        const std::string& out_dir, const RunBudget& budget);

}  // namespace mvam::train
