#pragma once
// The policy's model (plain tensors in and out): frozen frame encoder, text encoder and image autoencoder, the
// memory (Recap Compressor + Cue Gate), the video backbone, and the action decoder the backbone calls for
// (UNet → Video Former + diffusion action head; DiT → flow action transformer). Both the runtime (Policy) and the
// Stage 2 trainer call these stages.
//
//   PolicyModel model(cfg);
//   PolicyBatch b{context_latents, text, model->compress(history), proprio};
//   auto f = model->features(b);                       // one backbone forward, Pathway 1 gets G
//   auto loss = model->action_loss(f, b, actions);     // Stage 2 (Pathway 2 gets G)
//   at::Tensor a = model->sample_actions(f, b, seed);  // inference, normalised [B, H_a, 7]
//   auto q = model->gate(f, b).prob;                   // [B]
//
// Submodule names (checkpoint keys "model/<name>.…"): autoencoder, backbone, recap, cue_gate (with memory), ahead
// (with memory and recon.ahead > 0: the look-ahead decoder Stage 2 trains beside the memory, never run at inference),
// video_former + action_head (UNet) or action_transformer (DiT), normalizer (dataset statistics).
// Variants (run.variant): "none" builds no recap / gate and passes no G anywhere; "pathway1" gives G to the
// backbone only, "pathway2" to the action decoder only, "full" to both.
#include <cstdint>
#include <deque>
#include <memory>
#include <string>
#include <vector>

#include <ATen/core/Generator.h>
#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/backbone/text_encoder.h"
#include "memoryvam/backbone/video_backbone.h"
#include "memoryvam/core/config.h"
#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/memory/recap_compressor.h"
#include "memoryvam/memory/recon_decoder.h"
#include "memoryvam/policy/diffusion_action_head.h"
#include "memoryvam/policy/flow_action_transformer.h"
#include "memoryvam/policy/video_former.h"

namespace mvam::policy {

/// One batch for the stages below (training sample or inference step).
struct PolicyBatch {
  /// context [B, r, C, h, w]: autoencoder latents of the r most recent context frames, oldest first.
  at::Tensor context;
  /// The instruction encodings (TextEncoder::encode): tokens [B, L, D_text], mask [B, L], pooled [B, D_lang].
  backbone::TextEncoding text;
  /// G [B, K, d] and its mask [B, K] (RecapOutput::none for the "none" variant).
  memory::RecapOutput memory;
  /// proprio [B, D_prop] normalised (undefined when policy.proprio_dim = 0).
  at::Tensor proprio;
};

/// Dataset statistics kept with the weights (buffers, so they travel in every checkpoint).
class NormalizerImpl : public torch::nn::Cloneable<NormalizerImpl> {
 public:
  NormalizerImpl(int64_t action_dim, int64_t proprio_dim);
  void reset() override;
  int64_t action_dim, proprio_dim;
  at::Tensor action_mean, action_std, proprio_mean, proprio_std;  ///< [7], [7], [D_prop], [D_prop]
};
TORCH_MODULE(Normalizer);

class PolicyModelImpl : public torch::nn::Module {
 public:
  /// Builds every component from the preset: [run], memory sections, [autoencoder], [frame_encoder],
  /// [text_encoder], [unet]/[dit], [video_former], [action_head] / [action_transformer], [policy].
  /// Widths shared between areas (feature width, frame count, K, d, D_lang) are taken from the built parts;
  /// a preset whose cue_gate.d_vis / d_lang disagree with the backbone / text encoder is an mvam::Error.
  explicit PolicyModelImpl(const core::Config& cfg);

  /// images [B, 3, H, W] in [−1, 1] → history entries x [B, D_clip] (frozen frame encoder, no grad).
  at::Tensor embed_frames(const at::Tensor& images);
  /// images [B, 3, H, W] in [−1, 1] → backbone latents [B, C, h, w] (frozen autoencoder, no grad).
  at::Tensor frame_latents(const at::Tensor& images);
  /// Training path: G from a padded history batch (RecapOutput::none when memory is off).
  memory::RecapOutput compress(const memory::HistoryBatch& history);
  /// No memory: an all-false G of batch B.
  memory::RecapOutput no_memory(int64_t batch) const;
  /// One backbone forward at its feature noise level (seeded), Pathway 1 receiving G when in_backbone().
  backbone::BackboneFeatures features(const PolicyBatch& batch, uint64_t seed = 0);
  /// The same pass with the future frames' noise given: noise [B, H_v, C, h, w] (VideoBackbone::features_from_noise).
  backbone::BackboneFeatures features(const PolicyBatch& batch, const at::Tensor& noise);
  /// Action loss on normalised actions [B, H_a, 7] (EDM for the diffusion head, flow matching for the DiT's).
  /// Each chunk is noised noise_samples times against the same features (Stage2Options::noise_samples).
  ActionLoss action_loss(const backbone::BackboneFeatures& features, const PolicyBatch& batch,
                         const at::Tensor& actions, c10::optional<at::Generator> generator = c10::nullopt,
                         int64_t noise_samples = 1);
  /// Sampled normalised action chunk [B, H_a, 7], deterministic for a seed.
  at::Tensor sample_actions(const backbone::BackboneFeatures& features, const PolicyBatch& batch, uint64_t seed);
  /// The same from the sampler's starting noise [B, H_a, 7] (rows of different episodes draw their own).
  at::Tensor sample_actions(const backbone::BackboneFeatures& features, const PolicyBatch& batch,
                            const at::Tensor& noise);
  /// The starting noise sample_actions draws for B rows from one seed: [B, H_a, 7].
  at::Tensor action_noise(int64_t batch, uint64_t seed) const;
  /// Cue Gate q from the pooled features, G and ℓ. Throws mvam::Error when memory is off (no gate exists).
  memory::CueGateOutput gate(const backbone::BackboneFeatures& features, const PolicyBatch& batch);

  /// Parameters Stage 2 trains: recap, the backbone's injection projections, cue gate, look-ahead decoder, video
  /// former and action head (or action transformer). Everything else stays frozen.
  std::vector<at::Tensor> stage2_parameters();

  /// Moves every part, the frame encoder included, to `device` (the text encoder stays on the CPU: its encodings
  /// are cached per instruction and moved by the caller).
  void to_device(const c10::Device& device);
  /// Where the model computes: where its modules are (the CPU until moved), read off an always-present buffer so
  /// that a plain `to(device)` (as the trainers do) keeps it true.
  c10::Device device() const { return normalizer->action_mean.device(); }

  bool has_memory() const { return memory_config.enabled(); }
  int64_t horizon() const;
  int64_t action_dim() const;
  int64_t proprio_dim() const { return proprio_dim_; }
  /// r, the context frames the backbone reads.
  int64_t context_frames() const;

  memory::MemoryConfig memory_config;
  std::string kind;  ///< "unet" or "dit"
  std::shared_ptr<backbone::FrameEncoder> frame_encoder;
  std::shared_ptr<backbone::TextEncoder> text_encoder;
  backbone::ImageAutoencoder autoencoder{nullptr};
  std::shared_ptr<backbone::VideoBackbone> backbone;
  memory::RecapCompressor recap{nullptr};
  memory::CueGate cue_gate{nullptr};
  memory::ReconDecoder ahead{nullptr};
  VideoFormer video_former{nullptr};
  DiffusionActionHead action_head{nullptr};
  FlowActionTransformer action_transformer{nullptr};
  Normalizer normalizer{nullptr};

 private:
  int64_t proprio_dim_ = 0;
};
TORCH_MODULE(PolicyModel);

/// Per-episode state of B environments running in lockstep (memory rows and context frames kept per row).
struct PolicyEpisodeState {
  /// Streaming memory over every observed frame (null when memory is off).
  std::unique_ptr<memory::StreamingRecap> memory;
  /// One observed frame: the preprocessed images [B, 3, H, W] and, once a backbone context needed it, its
  /// autoencoder latents [B, C, h, w].
  struct RecentFrame {
    at::Tensor image, latent;
  };
  /// Recent frames, newest last; the context takes every frame_stride-th one. Latents are computed at infer time,
  /// in one batch for the frames observed since the last call, so an observe-only step does not pay the
  /// autoencoder, and a frame the stride skips never does.
  std::deque<RecentFrame> recent_frames;
  int64_t steps = 0;
};

}  // namespace mvam::policy
