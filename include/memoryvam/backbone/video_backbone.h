#pragma once
// The interface both video backbones (VideoUNet: EDM, VideoDiT: rectified flow) implement, what they return to
// the trainers and to the action decoders, and the factory that builds one from a preset.
//
//   auto bb = mvam::backbone::make_video_backbone(cfg);      // run.backbone = "unet" or "dit"
//   mvam::backbone::VideoConditioning cond{text.tokens, text.mask, recap.tokens, recap.mask};
//   auto l = bb->loss(context, future, cond);                // context [B, r, C, h, w], future [B, H_v, C, h, w]
//   l.loss.backward();
//   auto f = bb->features(context, cond);                    // one forward at the fixed feature noise level
//   auto video = bb->rollout(context, cond, /*num_chunks=*/4, {});   // [B, 4·H_v, C, h, w]
//
// Latents are the autoencoder's scaled latents (ImageAutoencoder::to_latents). Frames inside a clip are ordered
// oldest first; the model sees F = r + H_v frames: r clean context frames, then H_v frames to generate.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <ATen/core/Tensor.h>
#include <torch/nn/module.h>

namespace mvam::core {
class Config;
}

namespace mvam::backbone {

/// Conditioning of a clip. Memory G comes from memory::RecapCompressor (RecapOutput{tokens, mask}).
struct VideoConditioning {
  at::Tensor text_tokens;  ///< [B, L, D_text] (TextEncoding::tokens)
  at::Tensor text_mask;    ///< [B, L] bool, true = valid; undefined = all valid
  at::Tensor memory;       ///< G [B, K, d]; undefined = no memory (Pathway 1 off)
  at::Tensor memory_mask;  ///< [B, K] bool, true = valid; undefined = all valid
};

/// Features for the action decoders from one forward pass (VPP's one-step feature extraction).
struct BackboneFeatures {
  /// [B, F, N_tok, D_vis]: per-frame feature tokens for the Video Former, F = r + H_v (context frames first).
  at::Tensor frame_tokens;
  /// Per layer l: [B, N_l, D_l] hidden tokens, for the DiT action transformer's per-layer cross-attention.
  /// UNet: one entry per decoder (up) level, N_l = F·h_l·w_l. DiT: one entry per block, N = F·n_patches.
  std::vector<at::Tensor> layer_tokens;
  /// [B, D_pool]: mean of the deepest features over frames and positions, for the Cue Gate (cue_gate.d_vis).
  at::Tensor pooled;
};

/// Sizes of BackboneFeatures, known without running the model.
struct FeatureDims {
  int64_t num_frames = 0;        ///< F
  int64_t tokens_per_frame = 0;  ///< N_tok
  int64_t token_dim = 0;         ///< D_vis
  int64_t pooled_dim = 0;        ///< D_pool
  std::vector<int64_t> layer_num_tokens;  ///< N_l
  std::vector<int64_t> layer_dims;        ///< D_l
};

/// The latent clip geometry of a backbone.
struct VideoShape {
  int64_t context_frames = 4;  ///< r
  int64_t future_frames = 4;   ///< H_v
  int64_t channels = 4;        ///< C (autoencoder latent channels)
  int64_t height = 8;          ///< h
  int64_t width = 8;           ///< w
};

/// The training loss of one batch. All fields are scalars except per_sample [B].
struct VideoLoss {
  at::Tensor loss;        ///< the optimised value (EDM: λ(σ)-weighted denoising MSE; flow: velocity MSE)
  at::Tensor mse;         ///< unweighted MSE of the clean-latent estimate vs the true future latents
  at::Tensor per_sample;  ///< [B] the optimised value per sample
};

/// Explicit noise for a loss evaluation (tests, reproducible evaluation). Undefined fields are drawn from
/// libtorch's default generator.
struct NoiseDraw {
  at::Tensor noise;  ///< ε [B, H_v, C, h, w]
  at::Tensor level;  ///< [B]: σ (UNet, EDM) or t ∈ [0, 1] (DiT, rectified flow)
};

struct SampleOptions {
  /// Network evaluations per chunk (Heun: ≈ 2 per step); 0 = the preset's default.
  int64_t num_steps = 0;
  /// UNet only: "heun", "euler", "ddim"; empty = the preset's default.
  std::string sampler;
  /// Seed of the initial noise (each chunk of a rollout uses seed + chunk index).
  uint64_t seed = 0;
};

/// What a video backbone offers the trainers, the policy and the evaluation.
class VideoBackbone {
 public:
  virtual ~VideoBackbone() = default;

  /// The backbone as a module (parameters, train()/eval(), to(device), save/load; register it as a submodule).
  virtual std::shared_ptr<torch::nn::Module> module() = 0;
  /// "unet" or "dit".
  virtual std::string kind() const = 0;
  virtual VideoShape video_shape() const = 0;
  virtual FeatureDims feature_dims() const = 0;

  /// True when the model was built with Pathway 1 weights (memory K/V or G projection).
  virtual bool has_memory() const = 0;
  /// The Pathway 1 parameters (UNet: every to_k_mem/to_v_mem; DiT: mem_proj), for the 10× learning-rate group in
  /// Stage 1 and the trainable "injection projections" in Stage 2. Empty without memory.
  virtual std::vector<at::Tensor> memory_parameters() = 0;
  /// The names (as in module()->named_parameters()) of memory_parameters().
  virtual std::vector<std::string> memory_parameter_names() = 0;
  /// Warm start: after loading a memoryless checkpoint into a model with memory, re-initialise the Pathway 1
  /// weights from the loaded text weights (UNet: copy text K/V into memory K/V; DiT: nothing to copy).
  virtual void init_memory_from_text() = 0;

  /// Training loss on one batch. context [B, r, C, h, w], future [B, H_v, C, h, w].
  virtual VideoLoss loss(const at::Tensor& context, const at::Tensor& future, const VideoConditioning& cond,
                         const NoiseDraw& draw = {}) = 0;

  /// One network evaluation returning the clean estimate of the future frames [B, H_v, C, h, w] from noisy
  /// future frames x [B, H_v, C, h, w] at level [B] (σ for the UNet, t for the DiT).
  virtual at::Tensor denoise(const at::Tensor& context, const at::Tensor& x, const at::Tensor& level,
                             const VideoConditioning& cond) = 0;

  /// Features from one forward pass with the future frames replaced by noise at `level` (default: the preset's
  /// feature level; the noise is drawn from a generator seeded with `seed`, so features are deterministic).
  BackboneFeatures features(const at::Tensor& context, const VideoConditioning& cond,
                            std::optional<double> level = std::nullopt, uint64_t seed = 0);
  /// The same pass with the future frames' noise ε [B, H_v, C, h, w] given (Stage 2 draws it per window, so a
  /// window's features do not depend on the batch it lands in).
  virtual BackboneFeatures features_from_noise(const at::Tensor& context, const VideoConditioning& cond,
                                               const at::Tensor& noise, std::optional<double> level = std::nullopt) = 0;
  /// The feature noise ε [batch, H_v, C, h, w] that features() draws for `seed` (standard normal, CPU).
  at::Tensor feature_noise(int64_t batch, uint64_t seed) const;

  /// Generates H_v future frames [B, H_v, C, h, w] after context [B, r, C, h, w]. No gradient is tracked.
  virtual at::Tensor sample(const at::Tensor& context, const VideoConditioning& cond,
                            const SampleOptions& options = {}) = 0;

  /// Iterative prediction: sample a chunk, append it, take the last r frames as the next context, repeat.
  /// Returns the num_chunks·H_v generated frames [B, num_chunks·H_v, C, h, w]. The conditioning stays fixed.
  at::Tensor rollout(const at::Tensor& context, const VideoConditioning& cond, int64_t num_chunks,
                     const SampleOptions& options = {});
};

/// Builds the backbone run.backbone names from its section ([unet] or [dit]) plus [edm] / [flow],
/// [autoencoder] (latent channels and size) and [text_encoder] (D_text). Pathway 1 is built when run.variant is
/// "pathway1" or "full" (memory width d = recap.dim); `with_memory` overrides that choice.
std::shared_ptr<VideoBackbone> make_video_backbone(const core::Config& cfg,
                                                   std::optional<bool> with_memory = std::nullopt);

/// Parameter counts of the autoencoder and both backbones as the preset configures them, computed analytically
/// (the paper preset is too large to build just to count it): "backbone.autoencoder", "backbone.unet" (without
/// Pathway 1 weights), "backbone.unet.memory" (the per-layer memory K/V), "backbone.dit", "backbone.dit.memory"
/// (mem_proj). The frame and text encoders have no trainable parameters. Tests check them against built models.
std::vector<std::pair<std::string, int64_t>> parameter_counts(const core::Config& cfg);

}  // namespace mvam::backbone
