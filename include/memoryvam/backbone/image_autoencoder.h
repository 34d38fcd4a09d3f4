#pragma once
// KL-regularised convolutional image autoencoder in the manner of SVD's / Stable Diffusion's VAE: frames in
// [-1, 1] are mapped to a diagonal-Gaussian posterior over latents with a downsample factor 2^(levels−1).
// Trained once by `memoryvam train autoencoder` (reconstruction + kl_weight·KL), frozen afterwards.
//
//   mvam::backbone::ImageAutoencoder ae(mvam::backbone::ImageAutoencoderOptions(/*latent_channels=*/4));
//   auto post = ae->encode(frames);            // frames [B, 3, 64, 64] → mean/logvar [B, 4, 8, 8]
//   auto z = ae->to_latents(frames);           // scaled posterior mean: what the video backbones see
//   auto rec = ae->from_latents(z);            // [B, 3, 64, 64]
//   auto l = ae->loss(frames);                 // {loss, recon, kl}
//
// Weights: encoder_conv_in [c0, 3, 3, 3]; encoder_down.<i>.<j> (level i: num_res_blocks ResBlocks, then a
// stride-2 conv [c_i, c_i, 3, 3] on all but the last level); encoder_mid (ResBlock); encoder_norm_out;
// encoder_conv_out [2·C, c_last, 3, 3] (mean and logvar channels). The decoder mirrors it: decoder_conv_in
// [c_last, C, 3, 3], decoder_mid, decoder_up.<k>.<j> (coarsest level first; nearest ×2 then a conv3×3 on all
// but the finest), decoder_norm_out, decoder_conv_out [3, c0, 3, 3]. Buffer latent_scale [] (1 until
// calibrate_latent_scale runs).
#include <vector>

#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "memoryvam/backbone/conv_blocks.h"

namespace mvam::core {
class Config;
}

namespace mvam::backbone {

struct ImageAutoencoderOptions {
  explicit ImageAutoencoderOptions(int64_t latent_channels = 4) : latent_channels_(latent_channels) {}
  /// C: latent channels.
  TORCH_ARG(int64_t, latent_channels);
  /// Square frame side the autoencoder is used at (64 for membench); only for shape bookkeeping.
  TORCH_ARG(int64_t, image_size) = 64;
  /// Width of the first level; level i has base_channels · channel_mult[i]. Downsample factor = 2^(levels−1).
  TORCH_ARG(int64_t, base_channels) = 32;
  TORCH_ARG(std::vector<int64_t>, channel_mult) = std::vector<int64_t>{1, 2, 2, 4};
  TORCH_ARG(int64_t, num_res_blocks) = 1;
  /// Weight of the KL term (SD: 1e-6; larger for these small latents).
  TORCH_ARG(double, kl_weight) = 1e-6;
  /// Std the scaled latents get after calibrate_latent_scale (match the backbone's σ_data for EDM).
  TORCH_ARG(double, latent_std) = 0.5;

 public:  // TORCH_ARG leaves the access at private
  /// Reads [autoencoder]: latent_channels, image_size, base_channels, channel_mult, num_res_blocks,
  /// kl_weight, latent_std; validates.
  static ImageAutoencoderOptions from(const core::Config& cfg);
  /// Throws mvam::Error unless sizes are positive and image_size is divisible by the downsample factor.
  void validate() const;
  int64_t downsample_factor() const { return int64_t{1} << (channel_mult().size() - 1); }
  int64_t latent_size() const { return image_size() / downsample_factor(); }
};

/// Diagonal Gaussian posterior q(z | x): mean and log-variance, each [B, C, h, w].
struct LatentPosterior {
  at::Tensor mean, logvar;
  /// mean + exp(½·logvar)·ε.
  at::Tensor sample() const;
  /// KL(q ‖ N(0, I)) summed over C, h, w, [B].
  at::Tensor kl() const;
};

/// The autoencoder's training loss: loss = recon + kl_weight · kl / (3·H·W), all scalars.
/// recon = mean squared error per pixel; kl = mean over the batch of the per-sample KL sum.
struct AutoencoderLoss {
  at::Tensor loss, recon, kl;
};

class ImageAutoencoderImpl : public torch::nn::Cloneable<ImageAutoencoderImpl> {
 public:
  explicit ImageAutoencoderImpl(const ImageAutoencoderOptions& options);
  void reset() override;

  /// frames [B, 3, H, W] in [-1, 1] → posterior over [B, C, H/f, W/f].
  LatentPosterior encode(const at::Tensor& frames);
  /// z [B, C, h, w] (unscaled) → frames [B, 3, h·f, w·f] (not clamped).
  at::Tensor decode(const at::Tensor& z);
  /// Encode, sample (or take the mean), decode and score. frames [B, 3, H, W] in [-1, 1].
  AutoencoderLoss loss(const at::Tensor& frames, bool sample_posterior = true);

  /// Backbone-space latents: posterior mean · latent_scale, [B, C, h, w]. No gradient is tracked.
  at::Tensor to_latents(const at::Tensor& frames);
  /// Inverse of to_latents: decode(z / latent_scale), [B, 3, H, W], clamped to [-1, 1].
  at::Tensor from_latents(const at::Tensor& z);
  /// Sets latent_scale = latent_std / std(posterior means of `frames`) so backbone latents have std latent_std.
  /// Returns the new scale. frames [B, 3, H, W] in [-1, 1].
  double calibrate_latent_scale(const at::Tensor& frames);
  double latent_scale() const;

  ImageAutoencoderOptions options;
  torch::nn::Conv2d enc_conv_in{nullptr}, enc_conv_out{nullptr}, dec_conv_in{nullptr}, dec_conv_out{nullptr};
  torch::nn::ModuleList enc_down{nullptr}, dec_up{nullptr};
  ResBlock enc_mid{nullptr}, dec_mid{nullptr};
  torch::nn::GroupNorm enc_norm_out{nullptr}, dec_norm_out{nullptr};
  at::Tensor latent_scale_;
};
TORCH_MODULE(ImageAutoencoder);

/// uint8 frames [B, H, W, 3] (dataset layout) → float [B, 3, H, W] in [-1, 1]. Float input [B, 3, H, W] is
/// returned unchanged.
at::Tensor frames_to_model(const at::Tensor& frames);

}  // namespace mvam::backbone
