#pragma once
// Held-out video prediction (paper Sec. 4, Table 3a-style): how well a Stage 1 model predicts the frames that
// follow a context window, with or without episodic memory.
//
//   mvam::train::Stage1Model model(cfg);  mvam::core::load_checkpoint(path, *model);
//   auto demos = mvam::eval::encode_heldout({"heldout/bowl_x3.hdf5"}, model->autoencoder,
//                                           *mvam::backbone::make_frame_encoder(cfg));   // read and encoded once
//   auto clips = mvam::eval::prediction_clips(demos, model->backbone->video_shape(), opts);
//   auto r = mvam::eval::evaluate_video_prediction(*model, clips, opts);
//   for (auto& row : r.rows) ...;     // one row per task and rollout length (1, 2, 4, 8 chunks of H_v frames)
//
// For each held-out demo, `windows_per_demo` start steps t are spread evenly over the steps that leave room for
// the longest rollout. The model sees the r context frames ending at t, the instruction and, when it has memory,
// the history x_0..x_t (no noise). It samples the longest rollout once (iterative prediction: every chunk is fed
// back as context); the first n chunks give the n-chunk result. The memory G stays the one built at t during the
// rollout (generated frames are not embedded). Errors are against the real frames:
//   latent_mse   mean squared error of the predicted latents vs the autoencoder latents of the true frames,
//                over all predicted frames up to that length;
//   ssim, psnr   of the last predicted frame, decoded to RGB in [0, 1], vs the true frame at the autoencoder's size;
//   lpips        of that frame too, with the AlexNet LPIPS weights of `lpips_weights` (metrics/lpips.h);
//   fvd          over all clips ("all" rows only): the Fréchet distance between the feature network's features
//                (`fvd_network`, metrics/fvd.h) of the predicted videos and of the real ones, every frame up to
//                that length, resized to `fvd_size`.
// LPIPS and FVD need published weights that are not shipped; without them the table says they were skipped.
#include <cstdint>
#include <limits>
#include <optional>
#include <utility>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>
#include <torch/arg.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/train/stage1.h"

namespace mvam::eval {

struct VideoPredictionOptions {
  /// Rollout lengths in chunks of H_v frames (1 = single-chunk prediction). The largest sets the room needed.
  TORCH_ARG(std::vector<int64_t>, chunks) = std::vector<int64_t>{1, 2, 4, 8};
  /// Start steps per held-out demo.
  TORCH_ARG(int64_t, windows_per_demo) = 2;
  /// Clips sampled together.
  TORCH_ARG(int64_t, batch_size) = 8;
  /// Sampler network evaluations per chunk (0 = the preset's).
  TORCH_ARG(int64_t, num_steps) = 0;
  /// Seed of the sampling noise (the same for every model, so models are compared on the same draws).
  TORCH_ARG(uint64_t, seed) = 0;
  /// LPIPS weights (AlexNet, metrics/lpips.h); "" = LPIPS skipped.
  TORCH_ARG(std::string, lpips_weights) = "";
  /// TorchScript video feature network for FVD (metrics/fvd.h, e.g. the Kinetics-400 I3D); "" = FVD skipped.
  TORCH_ARG(std::string, fvd_network) = "";
  /// Side the frames are resized to (bilinear) before the FVD network: I3D reads 224 × 224; 0 = as decoded.
  TORCH_ARG(int64_t, fvd_size) = 224;
  /// compare_video_prediction also measures the stop ratio on generated video (eval/generated_stop_ratio.h).
  TORCH_ARG(bool, stop_ratio) = true;
  /// Where compare_video_prediction runs the models ("cpu", "cuda", "cuda:N"); clips and scores stay on the CPU.
  TORCH_ARG(std::string, device) = "cpu";

 public:
  void validate() const;
};

/// A held-out demonstration as the world model reads it: what both clip kinds (prediction_clips here, stop_clips in
/// eval/generated_stop_ratio.h) are cut from, so eval-video reads and encodes each demo once.
struct HeldOutDemo {
  std::string task, instruction;
  /// t* (eval/gate_replay.h); -1 when the demo did not complete or its task is not in the registry.
  int64_t completion_step = -1;
  at::Tensor frames;      ///< [T, 3, S, S] in [−1, 1] at the autoencoder's size S
  at::Tensor latents;     ///< [T, C, h, w] autoencoder latents
  at::Tensor embeddings;  ///< [T, D_clip] frame-encoder embeddings x_t
  int64_t length() const { return frames.size(0); }
};
/// Reads every demo of `files` (datasets or folders of them) and encodes it with the frozen autoencoder and frame
/// encoder.
std::vector<HeldOutDemo> encode_heldout(const std::vector<std::string>& files, backbone::ImageAutoencoder& autoencoder,
                                        const backbone::FrameEncoder& encoder);

/// The world model's rollout of `chunks` chunks for a batch of B clips: text conditioning from `instructions`
/// [B], memory (when the model has Pathway 1) from `histories` [B] of [t + 1, D_clip] as evaluation reads them, and
/// the sampler's noise from `seed`. context [B, r, C, h, w] -> [B, chunks · H_v, C, h, w]. Inputs and the result
/// are CPU tensors; the rollout runs where the model is.
at::Tensor predict_clips(train::Stage1ModelImpl& model, const at::Tensor& context,
                         const std::vector<std::string>& instructions, const std::vector<at::Tensor>& histories,
                         int64_t chunks, int64_t num_steps, uint64_t seed);

/// Latents [n, C, h, w] (CPU) → frames [n, 3, S, S] in [−1, 1] on the CPU, decoded where the model's autoencoder is.
at::Tensor decode_latents(train::Stage1ModelImpl& model, const at::Tensor& z);

/// Held-out evaluation clips of one backbone geometry, built once and shared by every compared model.
struct PredictionClips {
  std::vector<std::string> tasks;         ///< [N_clip] task of each clip
  std::vector<std::string> instructions;  ///< [N_clip]
  at::Tensor context;         ///< [N_clip, r, C, h, w] latents of the context frames (ending at t)
  at::Tensor future_latents;  ///< [N_clip, L_pred, C, h, w] latents of the L_pred = max(chunks)·H_v true next frames
  at::Tensor future_frames;   ///< [N_clip, L_pred, 3, S, S] true next frames in [0, 1] at the autoencoder size S
  std::vector<at::Tensor> histories;  ///< [N_clip] of [t+1, D_clip]: embeddings x_0..x_t of each clip
  int64_t size() const { return static_cast<int64_t>(tasks.size()); }
};

/// Picks the windows of every demo. `shape` gives r and H_v (the backbone's video_shape()). Throws mvam::Error when
/// no demo is long enough for the longest rollout.
PredictionClips prediction_clips(const std::vector<HeldOutDemo>& demos, const backbone::VideoShape& shape,
                                 const VideoPredictionOptions& options);

struct VideoPredictionRow {
  std::string task;  ///< a task name, or "all"
  int64_t chunks = 1;
  int64_t frames = 0;  ///< chunks · H_v
  int64_t clips = 0;
  double latent_mse = 0.0;
  double ssim = 0.0;  ///< mean last-frame SSIM
  double psnr = 0.0;  ///< mean last-frame PSNR (dB)
  double lpips = std::numeric_limits<double>::quiet_NaN();  ///< mean last-frame LPIPS; NaN = not measured
  double fvd = std::numeric_limits<double>::quiet_NaN();    ///< "all" rows only; NaN = not measured
};

struct VideoPredictionResult {
  bool memory = false;  ///< whether the model read the history (Pathway 1 on)
  std::vector<VideoPredictionRow> rows;  ///< per task, then "all", for every rollout length
};

/// Samples every clip's rollout with `model` and scores it. The model's autoencoder decodes the predictions.
VideoPredictionResult evaluate_video_prediction(train::Stage1ModelImpl& model, const PredictionClips& clips,
                                                const VideoPredictionOptions& options);

/// One table comparing several models: a row per model label and task, columns per rollout length (LPIPS and FVD
/// columns when measured; a note says which were skipped).
Table video_prediction_table(const std::vector<std::pair<std::string, VideoPredictionResult>>& results);

struct VideoEvaluation {
  Table prediction;
  /// Table 3c on generated video; empty when options.stop_ratio() is off or no held-out demo completed its task.
  std::optional<Table> stop_ratio;
};

/// `memoryvam eval-video`: loads each Stage 1 checkpoint (with the config it carries), scores all of them on the
/// same held-out clips (built with the first checkpoint's autoencoder and frame encoder; every checkpoint must
/// share its clip geometry) and returns the comparison tables. Labels are "<run.variant> <run folder>/<phase folder>
/// @<step>" (a memory phase's steps come on top of the memoryless steps it was warm-started from). The stop ratio's
/// windows and control rate come from the first checkpoint's config (eval/eval_config.h).
VideoEvaluation compare_video_prediction(const std::vector<std::string>& checkpoints,
                                         const std::vector<std::string>& files, const VideoPredictionOptions& options);

}  // namespace mvam::eval
