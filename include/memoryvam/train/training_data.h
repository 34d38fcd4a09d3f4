#pragma once
// The in-memory training set of Stage 1 / Stage 2: every demo of one or more membench (LIBERO-layout) HDF5 files,
// reduced to what the trainers read — frozen-autoencoder latents of the agentview frames, the embedding cache's
// per-frame history embeddings, actions, proprio and the instruction — plus batch assembly over windows.
//
//   auto data = mvam::train::TrainingData::load({"data/bowl_x3.hdf5", "data/swap2.hdf5"}, opts, &autoencoder);
//   mvam::data::WindowSampler sampler(data.lengths(), window_options);
//   auto batch = data.batch(sampler.sample(step, 8), mc.history, /*action_horizon=*/8);
//
// Frames are resized (area) to the autoencoder's image_size, encoded once without gradient, and dropped; the
// trainers never decode images. The latents are kept next to each dataset (FILE.latents.safetensors), so a later
// process with the same autoencoder reads them instead of the images.
#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/core/config.h"
#include "memoryvam/data/window_sampler.h"
#include "memoryvam/memory/history_cache.h"
#include "memoryvam/memory/memory_config.h"

namespace mvam::memory {
class RecapCompressorImpl;
}

namespace mvam::train {

/// One demo as the trainers see it (T = its length).
struct TrainingEpisode {
  std::string task, instruction, source;  ///< source = "<file>:<demo>"
  int64_t instruction_id = 0;             ///< index into TrainingData::instructions
  at::Tensor latents;                     ///< [T, C, h, w] float (undefined when loaded without an autoencoder)
  at::Tensor embeddings;                  ///< [T, D_clip] float (undefined when loaded without embeddings)
  at::Tensor actions;                     ///< [T, 7] float
  at::Tensor proprio;                     ///< [T, 8] float: ee_pos(3), ee_ori(3), gripper_states(2)
  int64_t length() const { return actions.size(0); }
};

struct TrainingDataOptions {
  /// Read the embedding cache next to each file (required by Stage 1 / Stage 2 with memory).
  bool embeddings = true;
  /// Expected FrameEncoder::name() of the caches ("" = do not check).
  std::string encoder_name;
  /// Use at most this many demos per file (0 = all).
  int64_t max_demos_per_file = 0;
  /// Only demos whose success attribute is true.
  bool successful_only = true;
  /// Frames per autoencoder batch when computing latents.
  int64_t encode_batch = 64;
  /// Read the latents from the cache next to each file (data/latent_cache.h) when it was made by this autoencoder
  /// from this version of the file; otherwise encode the frames and write the cache.
  bool latent_cache = true;
};

/// A batch of windows as tensors. Latent shapes: C x h x w; r context, H_v future, H_a action frames.
struct WindowBatch {
  at::Tensor context;          ///< [B, r, C, h, w] latents
  at::Tensor future;           ///< [B, H_v, C, h, w] latents
  at::Tensor future_valid;     ///< [B, H_v] bool (false: past the episode end, repeats the last frame)
  at::Tensor instruction_ids;  ///< [B] int64
  memory::HistoryBatch history;  ///< frames 0..t, padded / capped to history.t_max (clean, no noise)
  at::Tensor complete;         ///< [B] float Cue Gate labels (memory::eos_labels)
  at::Tensor step;             ///< [B] int64 t
  at::Tensor actions;          ///< [B, H_a, 7] raw actions a_t..a_{t+H_a-1} (past the end: the last action)
  at::Tensor proprio;          ///< [B, 8] raw proprio at t
  /// With batch(..., ahead = K > 0): the history's last frame x_t and x_{t+K} (the episode's last frame past its
  /// end), raw embeddings [B, D_clip] (or [B, P, D_clip]) — the memory's look-ahead target (memory::ReconOptions).
  at::Tensor ahead_from, ahead_to;

  /// Every field on `device` (the batch is built on the CPU; a run on another device moves it once per step).
  WindowBatch to(const c10::Device& device) const;
};

class TrainingData {
 public:
  /// Reads every file. With an autoencoder the frames become latents; with options.embeddings the cache next to
  /// each file is loaded and checked against the demo lengths. Throws mvam::Error naming the file for a missing
  /// cache, a length mismatch or an empty result.
  static TrainingData load(const std::vector<std::string>& files, const TrainingDataOptions& options,
                           backbone::ImageAutoencoder* autoencoder);

  /// Agentview frames for autoencoder training: every `frame_every`-th frame of every demo, resized to `size`,
  /// as uint8 [N, size, size, 3].
  static at::Tensor load_frames(const std::vector<std::string>& files, int64_t size, int64_t frame_every,
                                int64_t max_demos_per_file = 0);

  /// Builds the tensors for `windows`; history rows are frames 0..t capped at history.t_max by history.overflow.
  /// ahead > 0 also fills ahead_from / ahead_to.
  WindowBatch batch(const std::vector<data::Window>& windows, const memory::HistoryOptions& history,
                    int64_t action_horizon, int64_t w_eos, int64_t ahead = 0) const;

  std::vector<int64_t> lengths() const;
  /// Every action [N, 7] and proprio [N, 8] row (normalisation statistics).
  at::Tensor all_actions() const;
  at::Tensor all_proprio() const;
  /// Every history embedding [N, D_clip] (each of the P tokens of a frame is a row). Throws mvam::Error when the
  /// data was loaded without embeddings.
  at::Tensor all_embeddings() const;
  const std::vector<TrainingEpisode>& episodes() const { return episodes_; }
  /// Distinct instructions, sorted; TrainingEpisode::instruction_id indexes this list.
  const std::vector<std::string>& instructions() const { return instructions_; }
  /// Adds an episode (tests build data by hand). Its instruction is added to the vocabulary.
  void add(TrainingEpisode episode);

 private:
  std::vector<TrainingEpisode> episodes_;
  std::vector<std::string> instructions_;
};

/// TrainingData::load with the preset's autoencoder read from `autoencoder_path` and the preset's frame encoder
/// name checked against the embedding caches (read only when `embeddings`).
TrainingData load_training_data(const core::Config& cfg, const std::vector<std::string>& files,
                                const std::string& autoencoder_path, bool embeddings);

/// Sets the Recap Compressor's input standardisation to the per-dimension mean and std of every history embedding
/// in `data` (std clamped below at 1e-6, so a constant dimension stays finite); nothing without
/// recap.standardize_input. Stage 1 calls it before training, Stage 2 when its checkpoint brought no statistics.
void set_recap_input_stats(memory::RecapCompressorImpl& recap, const TrainingData& data);

/// Throws mvam::Error naming `who` when `data` is empty, lacks latents, or lacks embeddings although
/// `need_embeddings` (a memory variant reads the history).
void require_training_data(const TrainingData& data, bool need_embeddings, const std::string& who);

/// uint8 frames [N, H, W, 3] → float [N, 3, size, size] in [-1, 1] (area resampling when H, W differ from size).
at::Tensor frames_for_autoencoder(const at::Tensor& frames, int64_t size);

/// Datasets named on the command line: files as given, folders expanded to their *.hdf5 files (sorted).
std::vector<std::string> expand_dataset_paths(const std::vector<std::string>& paths);

}  // namespace mvam::train
