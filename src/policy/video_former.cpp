#include "memoryvam/policy/video_former.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::policy {

VideoFormerOptions VideoFormerOptions::from(const core::Config& cfg) {
  VideoFormerOptions o;
  o.dim(cfg.get_or<int64_t>("video_former.dim", o.dim()))
      .num_latents(cfg.get_or<int64_t>("video_former.num_latents", o.num_latents()))
      .max_frames(cfg.get_or<int64_t>("video_former.max_frames", o.max_frames()))
      .num_layers(cfg.get_or<int64_t>("video_former.num_layers", o.num_layers()))
      .num_heads(cfg.get_or<int64_t>("video_former.num_heads", o.num_heads()))
      .head_dim(cfg.get_or<int64_t>("video_former.head_dim", o.head_dim()))
      .ffn_mult(cfg.get_or<int64_t>("video_former.ffn_mult", o.ffn_mult()));
  return o;
}

void VideoFormerOptions::validate() const {
  if (in_dim() <= 0) throw Error("video_former: in_dim (backbone feature width) must be set and positive");
  if (dim() <= 0 || num_latents() <= 0 || max_frames() <= 0 || num_layers() <= 0 || num_heads() <= 0 ||
      head_dim() <= 0 || ffn_mult() <= 0)
    throw Error("video_former: dim, num_latents, max_frames, num_layers, num_heads, head_dim, ffn_mult must be positive");
}

VideoFormerLayerImpl::VideoFormerLayerImpl(const VideoFormerOptions& options_) : options(options_) { reset(); }

void VideoFormerLayerImpl::reset() {
  const int64_t d = options.dim();
  norm_cross = register_module("norm_cross", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  norm_ctx = register_module("norm_ctx", torch::nn::LayerNorm(torch::nn::LayerNormOptions({options.in_dim()})));
  norm_time = register_module("norm_time", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  cross = register_module("cross", nn::Attention(nn::AttentionOptions(d, options.num_heads(), options.head_dim())
                                                     .context_dim(options.in_dim())
                                                     .out_bias(true)));
  temporal = register_module(
      "temporal", nn::Attention(nn::AttentionOptions(d, options.num_heads(), options.head_dim()).out_bias(true)));
  ffn = register_module("ffn", nn::FeedForward(nn::FeedForwardOptions(d, options.ffn_mult()).pre_norm(true)));
}

at::Tensor VideoFormerLayerImpl::forward(const at::Tensor& latents, const at::Tensor& frame_tokens) {
  const int64_t B = latents.size(0), F = latents.size(1), L = latents.size(2), D = latents.size(3);
  const int64_t N = frame_tokens.size(2);
  // Spatial: each frame's latents read only that frame's tokens (frames folded into the batch).
  at::Tensor q = norm_cross(latents).reshape({B * F, L, D});
  at::Tensor ctx = norm_ctx(frame_tokens).reshape({B * F, N, options.in_dim()});
  at::Tensor x = latents + cross(q, ctx).view({B, F, L, D});
  // Temporal: each latent slot attends across the F frames (latents folded into the batch).
  at::Tensor t = norm_time(x).permute({0, 2, 1, 3}).reshape({B * L, F, D});
  x = x + temporal(t).view({B, L, F, D}).permute({0, 2, 1, 3});
  return x + ffn(x);
}

VideoFormerImpl::VideoFormerImpl(const VideoFormerOptions& options_) : options(options_) { reset(); }

void VideoFormerImpl::reset() {
  options.validate();
  const int64_t d = options.dim();
  latents = register_parameter("latents", torch::randn({options.num_latents(), d}) * 0.02);
  frame_embedding = register_parameter("frame_embedding", torch::randn({options.max_frames(), d}) * 0.02);
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.num_layers(); ++i) layers->push_back(VideoFormerLayer(options));
  norm_out = register_module("norm_out", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
}

at::Tensor VideoFormerImpl::forward(const at::Tensor& frame_tokens) {
  check_shape(frame_tokens, {-1, -1, -1, options.in_dim()}, "VideoFormer frame_tokens [B, F, N_tok, D_vis]");
  const int64_t B = frame_tokens.size(0), F = frame_tokens.size(1);
  if (F > options.max_frames())
    throw Error("VideoFormer: " + std::to_string(F) + " frames exceed video_former.max_frames = " +
                std::to_string(options.max_frames()) + "; raise it");
  // Every frame starts from the same learned latents, told apart by a learned frame embedding.
  at::Tensor x = latents.view({1, 1, options.num_latents(), options.dim()}) +
                 frame_embedding.slice(0, 0, F).view({1, F, 1, options.dim()});
  x = x.expand({B, F, options.num_latents(), options.dim()});
  for (const auto& layer : *layers) x = layer->as<VideoFormerLayer>()->forward(x, frame_tokens);
  return norm_out(x).reshape({B, F * options.num_latents(), options.dim()});
}

}  // namespace mvam::policy
