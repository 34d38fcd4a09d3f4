#pragma once
// Frozen per-frame encoder: one D_clip-wide embedding per camera frame, the history entries x_t the Recap
// Compressor reads. CLIP ViT-B/32 image embeddings are the paper's choice; this interface is what such an
// encoder implements. The built-in default needs no downloaded weights.
//
//   auto enc = mvam::backbone::make_frame_encoder(cfg);        // [frame_encoder] kind = "random_conv"
//   at::Tensor x = enc->encode(frames);                        // frames [B, 3, H, W] → [B, 512]
#include <cstdint>
#include <memory>
#include <string>

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

namespace mvam::core {
class Config;
}

namespace mvam::backbone {

/// A frozen, deterministic frame embedder.
class FrameEncoder {
 public:
  virtual ~FrameEncoder() = default;
  /// frames [B, 3, H, W]: uint8 in 0..255, or float in [-1, 1] (see frames_to_model) → embeddings [B, dim()].
  /// uint8 [B, H, W, 3] (the dataset layout) is accepted too. Runs without gradient; same input → same output.
  /// The frames may be on any device; the embeddings are computed and returned on the encoder's device().
  virtual at::Tensor encode(const at::Tensor& frames) const = 0;
  /// Moves the encoder's weights (the CPU until called).
  virtual void to(const c10::Device& device) = 0;
  virtual c10::Device device() const = 0;
  /// D_clip.
  virtual int64_t dim() const = 0;
  /// A short name recorded in embedding caches ("random_conv:seed=…:dim=512").
  virtual std::string name() const = 0;
};

/// [frame_encoder] kind = "random_conv": fixed-seed random convolution features that keep positions apart.
struct RandomConvFrameEncoderOptions {
  /// Output width D_clip.
  int64_t dim = 512;
  /// Seed of the fixed random weights.
  int64_t seed = 1234;
  /// Frames are resized to input_size × input_size first.
  int64_t input_size = 64;
  /// Feature channels of the two random conv layers.
  int64_t channels = 32;
  /// The features are average-pooled onto a grid × grid map, so the embedding says where things are.
  int64_t grid = 4;
  /// Per-entry RMS of the output (CLIP ViT-B/32 image embeddings have roughly 0.4–0.5).
  double rms = 0.5;
  void validate() const;
};

/// Default frame encoder. Two fixed random conv layers (5×5 stride 2, then 3×3 stride 2, ReLU), average-pooled
/// onto a grid×grid map; each channel's map has its mean over cells removed (so the uniform parts of a scene
/// cancel and the embedding is dominated by where things are), the channels·grid² values are mapped to dim by a
/// fixed random orthogonal-ish projection, and the vector is L2-normalised to norm rms·√dim.
class RandomConvFrameEncoder : public FrameEncoder {
 public:
  explicit RandomConvFrameEncoder(const RandomConvFrameEncoderOptions& options = {});
  at::Tensor encode(const at::Tensor& frames) const override;
  void to(const c10::Device& device) override;
  c10::Device device() const override { return w1_.device(); }
  int64_t dim() const override { return options_.dim; }
  std::string name() const override;

 private:
  RandomConvFrameEncoderOptions options_;
  at::Tensor w1_, b1_, w2_, b2_, proj_;
};

/// Builds the encoder [frame_encoder] names: kind "random_conv" (dim, seed, input_size, channels, grid, rms; dim
/// must equal history.d_clip) or "clip" (weights, num_heads, normalize; every size from the file, clip_encoders.h).
std::shared_ptr<FrameEncoder> make_frame_encoder(const core::Config& cfg);

}  // namespace mvam::backbone
