#include "memoryvam/backbone/image_autoencoder.h"

#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::backbone {

ImageAutoencoderOptions ImageAutoencoderOptions::from(const core::Config& cfg) {
  ImageAutoencoderOptions o(cfg.get<int64_t>("autoencoder.latent_channels"));
  o.image_size(cfg.get<int64_t>("autoencoder.image_size"))
      .base_channels(cfg.get<int64_t>("autoencoder.base_channels"))
      .channel_mult(cfg.get<std::vector<int64_t>>("autoencoder.channel_mult"))
      .num_res_blocks(cfg.get<int64_t>("autoencoder.num_res_blocks"))
      .kl_weight(cfg.get<double>("autoencoder.kl_weight"))
      .latent_std(cfg.get<double>("autoencoder.latent_std"));
  o.validate();
  return o;
}

void ImageAutoencoderOptions::validate() const {
  if (latent_channels() <= 0 || base_channels() <= 0 || num_res_blocks() <= 0 || image_size() <= 0)
    throw Error("autoencoder: latent_channels, base_channels, num_res_blocks and image_size must be positive");
  if (channel_mult().empty()) throw Error("autoencoder.channel_mult must list at least one level");
  for (int64_t m : channel_mult())
    if (m <= 0) throw Error("autoencoder.channel_mult entries must be positive");
  if (image_size() % downsample_factor())
    throw Error("autoencoder.image_size " + std::to_string(image_size()) + " is not divisible by the downsample factor " +
                std::to_string(downsample_factor()) + " (2^(levels-1)); change image_size or channel_mult");
  if (!(kl_weight() >= 0) || !(latent_std() > 0)) throw Error("autoencoder: kl_weight ≥ 0 and latent_std > 0 required");
}

at::Tensor LatentPosterior::sample() const { return mean + torch::exp(0.5 * logvar) * core::shard_randn(mean.sizes(), c10::nullopt, mean.options());
}

at::Tensor LatentPosterior::kl() const {
  return 0.5 * (mean.pow(2) + logvar.exp() - 1.0 - logvar).flatten(1).sum(1);
}

ImageAutoencoderImpl::ImageAutoencoderImpl(const ImageAutoencoderOptions& options_) : options(options_) { reset(); }

void ImageAutoencoderImpl::reset() {
  options.validate();
  const auto& mult = options.channel_mult();
  const int64_t levels = static_cast<int64_t>(mult.size());
  const int64_t c0 = options.base_channels(), C = options.latent_channels();
  const int64_t c_last = c0 * mult.back();
  auto conv = [](int64_t i, int64_t o, int64_t stride = 1) {
    return torch::nn::Conv2d(torch::nn::Conv2dOptions(i, o, 3).stride(stride).padding(1));
  };
  // Encoder: conv_in, per level ResBlocks then a stride-2 conv (not after the last), mid, norm, conv to 2C.
  enc_conv_in = register_module("encoder_conv_in", conv(3, c0));
  enc_down = register_module("encoder_down", torch::nn::ModuleList());
  int64_t ch = c0;
  for (int64_t i = 0; i < levels; ++i) {
    auto level = torch::nn::ModuleList();
    for (int64_t j = 0; j < options.num_res_blocks(); ++j) {
      level->push_back(ResBlock(ResBlockOptions(ch, c0 * mult[i])));
      ch = c0 * mult[i];
    }
    if (i + 1 < levels) level->push_back(conv(ch, ch, 2));
    enc_down->push_back(level);
  }
  enc_mid = register_module("encoder_mid", ResBlock(ResBlockOptions(c_last, c_last)));
  enc_norm_out = register_module("encoder_norm_out", torch::nn::GroupNorm(group_count(c_last), c_last));
  enc_conv_out = register_module("encoder_conv_out", conv(c_last, 2 * C));
  // Decoder: the mirror image, nearest-neighbour ×2 + conv for upsampling.
  dec_conv_in = register_module("decoder_conv_in", conv(C, c_last));
  dec_mid = register_module("decoder_mid", ResBlock(ResBlockOptions(c_last, c_last)));
  dec_up = register_module("decoder_up", torch::nn::ModuleList());
  ch = c_last;
  for (int64_t i = levels - 1; i >= 0; --i) {
    auto level = torch::nn::ModuleList();
    for (int64_t j = 0; j < options.num_res_blocks(); ++j) {
      level->push_back(ResBlock(ResBlockOptions(ch, c0 * mult[i])));
      ch = c0 * mult[i];
    }
    if (i > 0) level->push_back(conv(ch, ch));
    dec_up->push_back(level);
  }
  dec_norm_out = register_module("decoder_norm_out", torch::nn::GroupNorm(group_count(c0), c0));
  dec_conv_out = register_module("decoder_conv_out", conv(c0, 3));
  latent_scale_ = register_buffer("latent_scale", torch::tensor(1.0f));
}

LatentPosterior ImageAutoencoderImpl::encode(const at::Tensor& frames) {
  check_shape(frames, {-1, 3, -1, -1}, "autoencoder frames");
  const int64_t f = options.downsample_factor();
  if (frames.size(2) % f || frames.size(3) % f)
    throw Error("autoencoder frames " + shape_string(frames.sizes()) + ": height and width must be multiples of " + std::to_string(f));
  at::Tensor h = enc_conv_in(frames);
  for (const auto& level : *enc_down) {
    for (const auto& m : *level->as<torch::nn::ModuleList>()) {
      if (auto* rb = m->as<ResBlockImpl>()) h = rb->forward(h);
      else h = m->as<torch::nn::Conv2dImpl>()->forward(h);
    }
  }
  h = enc_conv_out(torch::silu(enc_norm_out(enc_mid(h))));
  auto parts = h.chunk(2, 1);
  return {parts[0], parts[1].clamp(-30.0, 20.0)};
}

at::Tensor ImageAutoencoderImpl::decode(const at::Tensor& z) {
  check_shape(z, {-1, options.latent_channels(), -1, -1}, "autoencoder latents");
  at::Tensor h = dec_mid(dec_conv_in(z));
  for (const auto& level : *dec_up) {
    for (const auto& m : *level->as<torch::nn::ModuleList>()) {
      if (auto* rb = m->as<ResBlockImpl>()) {
        h = rb->forward(h);
      } else {
        h = h.repeat_interleave(2, 2).repeat_interleave(2, 3);  // nearest ×2
        h = m->as<torch::nn::Conv2dImpl>()->forward(h);
      }
    }
  }
  return dec_conv_out(torch::silu(dec_norm_out(h)));
}

AutoencoderLoss ImageAutoencoderImpl::loss(const at::Tensor& frames, bool sample_posterior) {
  const LatentPosterior post = encode(frames);
  const at::Tensor rec = decode(sample_posterior ? post.sample() : post.mean);
  const at::Tensor recon = (rec - frames).pow(2).mean();
  const at::Tensor kl = post.kl().mean();
  const double pixels = 3.0 * frames.size(2) * frames.size(3);
  return {recon + options.kl_weight() * kl / pixels, recon, kl};
}

at::Tensor ImageAutoencoderImpl::to_latents(const at::Tensor& frames) {
  torch::NoGradGuard no_grad;
  return encode(frames).mean * latent_scale_;
}

at::Tensor ImageAutoencoderImpl::from_latents(const at::Tensor& z) {
  torch::NoGradGuard no_grad;
  return decode(z / latent_scale_).clamp(-1.0, 1.0);
}

double ImageAutoencoderImpl::calibrate_latent_scale(const at::Tensor& frames) {
  torch::NoGradGuard no_grad;
  const double std = encode(frames).mean.std().item<double>();
  if (!(std > 0)) throw Error("calibrate_latent_scale: the posterior means have zero spread; pass varied frames");
  latent_scale_.fill_(options.latent_std() / std);
  return latent_scale();
}

double ImageAutoencoderImpl::latent_scale() const { return latent_scale_.item<double>(); }

at::Tensor frames_to_model(const at::Tensor& frames) {
  if (frames.scalar_type() == torch::kByte) {
    check_shape(frames, {-1, -1, -1, 3}, "uint8 frames [B, H, W, 3]");
    return frames.permute({0, 3, 1, 2}).to(torch::kFloat).div(127.5).sub(1.0).contiguous();
  }
  check_shape(frames, {-1, 3, -1, -1}, "float frames [B, 3, H, W]");
  return frames;
}

}  // namespace mvam::backbone
