#include "memoryvam/backbone/frame_encoder.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/backbone/clip_encoders.h"
#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::backbone {

void RandomConvFrameEncoderOptions::validate() const {
  if (dim <= 0 || channels <= 0 || grid <= 0 || input_size < 4 * grid)
    throw Error("frame_encoder: dim, channels, grid must be positive and input_size ≥ 4·grid");
  if (input_size % 4) throw Error("frame_encoder.input_size must be a multiple of 4");
  if (!(rms > 0)) throw Error("frame_encoder.rms must be positive");
}

RandomConvFrameEncoder::RandomConvFrameEncoder(const RandomConvFrameEncoderOptions& options) : options_(options) {
  options_.validate();
  // Fixed random weights from their own generator: the same seed gives the same encoder everywhere.
  auto gen = at::detail::createCPUGenerator(static_cast<uint64_t>(options_.seed));
  const int64_t c = options_.channels;
  auto normal = [&](std::vector<int64_t> shape, double std) { return torch::randn(shape, gen, torch::kFloat) * std; };
  w1_ = normal({c, 3, 5, 5}, std::sqrt(2.0 / (3 * 25)));
  b1_ = normal({c}, 0.1);
  w2_ = normal({c, c, 3, 3}, std::sqrt(2.0 / (c * 9)));
  b2_ = normal({c}, 0.1);
  const int64_t in = c * options_.grid * options_.grid;
  proj_ = normal({in, options_.dim}, 1.0 / std::sqrt(static_cast<double>(options_.dim)));
}

at::Tensor RandomConvFrameEncoder::encode(const at::Tensor& frames_in) const {
  torch::NoGradGuard no_grad;
  at::Tensor x;
  if (frames_in.scalar_type() == torch::kByte && frames_in.dim() == 4 && frames_in.size(1) == 3 && frames_in.size(3) != 3) {
    x = frames_in.to(torch::kFloat).div(127.5).sub(1.0);  // uint8 [B, 3, H, W]
  } else {
    x = frames_to_model(frames_in).to(torch::kFloat);  // uint8 [B, H, W, 3] or float [B, 3, H, W]
  }
  check_shape(x, {-1, 3, -1, -1}, "frame encoder frames");
  x = x.to(w1_.device());
  const int64_t s = options_.input_size;
  if (x.size(2) != s || x.size(3) != s) {
    x = (x.size(2) >= s && x.size(3) >= s) ? torch::adaptive_avg_pool2d(x, {s, s})
                                           : torch::nn::functional::interpolate(
                                               x, torch::nn::functional::InterpolateFuncOptions()
                                                      .size(std::vector<int64_t>{s, s})
                                                      .mode(torch::kBilinear)
                                                      .align_corners(false));
  }
  // Two random conv layers, then a coarse grid of average-pooled features.
  at::Tensor h = torch::relu(torch::conv2d(x, w1_, b1_, 2, 2));
  h = torch::relu(torch::conv2d(h, w2_, b2_, 2, 1));
  h = torch::adaptive_avg_pool2d(h, {options_.grid, options_.grid}).flatten(2);  // [B, c, g²]
  // Remove each channel's scene-wide mean: what stays says where things are, not what the table looks like.
  h = (h - h.mean(2, /*keepdim=*/true)).flatten(1);
  at::Tensor e = torch::matmul(h, proj_);
  const double norm = options_.rms * std::sqrt(static_cast<double>(options_.dim));
  return e / e.norm(2, 1, /*keepdim=*/true).clamp_min(1e-8) * norm;
}

void RandomConvFrameEncoder::to(const c10::Device& device) {
  for (at::Tensor* t : {&w1_, &b1_, &w2_, &b2_, &proj_}) *t = t->to(device);
}

std::string RandomConvFrameEncoder::name() const {
  return "random_conv:seed=" + std::to_string(options_.seed) + ":dim=" + std::to_string(options_.dim) +
         ":channels=" + std::to_string(options_.channels) + ":grid=" + std::to_string(options_.grid) +
         ":input=" + std::to_string(options_.input_size);
}

std::shared_ptr<FrameEncoder> make_frame_encoder(const core::Config& cfg) {
  const std::string kind = cfg.get_or<std::string>("frame_encoder.kind", "random_conv");
  if (kind == "clip") {
    // Every size, the width D_clip included, comes from the file; the consumers check it against history.d_clip.
    ClipFrameEncoderOptions o;
    o.weights = cfg.get_or<std::string>("frame_encoder.weights", "");
    o.num_heads = cfg.get_or<int64_t>("frame_encoder.num_heads", 0);
    o.normalize = cfg.get_or<bool>("frame_encoder.normalize", false);
    return std::make_shared<ClipFrameEncoder>(o);
  }
  if (kind != "random_conv")
    throw Error("frame_encoder.kind \"" + kind + "\" is unknown; use \"random_conv\" (built in) or \"clip\" (with weights)");
  RandomConvFrameEncoderOptions o;
  o.dim = cfg.get_or<int64_t>("frame_encoder.dim", o.dim);
  o.seed = cfg.get_or<int64_t>("frame_encoder.seed", o.seed);
  o.input_size = cfg.get_or<int64_t>("frame_encoder.input_size", o.input_size);
  o.channels = cfg.get_or<int64_t>("frame_encoder.channels", o.channels);
  o.grid = cfg.get_or<int64_t>("frame_encoder.grid", o.grid);
  o.rms = cfg.get_or<double>("frame_encoder.rms", o.rms);
  if (cfg.has("history.d_clip") && cfg.get<int64_t>("history.d_clip") != o.dim)
    throw Error("frame_encoder.dim (" + std::to_string(o.dim) + ") must equal history.d_clip (" +
                std::to_string(cfg.get<int64_t>("history.d_clip")) + ")");
  return std::make_shared<RandomConvFrameEncoder>(o);
}

}  // namespace mvam::backbone
