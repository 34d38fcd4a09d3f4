#include "memoryvam/backbone/video_dit.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::backbone {

namespace {
constexpr int64_t kTimeFreqDim = 256;

at::Tensor layer_norm(const at::Tensor& x) { return torch::layer_norm(x, {x.size(-1)}, {}, {}, 1e-6); }

// Fixed 3-D position codes: the width is split between frame, row and column sinusoids.
at::Tensor position_codes(int64_t frames, int64_t rows, int64_t cols, int64_t dim) {
  const int64_t dt = (dim / 2) / 2 * 2, dr = ((dim - dt) / 2) / 2 * 2, dc = dr;
  const auto idx = torch::arange(frames * rows * cols, torch::kLong);
  const auto f = torch::div(idx, rows * cols, "floor").to(torch::kFloat);
  const auto r = torch::remainder(torch::div(idx, cols, "floor"), rows).to(torch::kFloat);
  const auto c = torch::remainder(idx, cols).to(torch::kFloat);
  std::vector<at::Tensor> parts{nn::sinusoidal_embedding(f, dt), nn::sinusoidal_embedding(r, dr),
                                nn::sinusoidal_embedding(c, dc)};
  if (dt + dr + dc < dim) parts.push_back(torch::zeros({idx.size(0), dim - dt - dr - dc}));
  return torch::cat(parts, 1);
}
}  // namespace

// ---------------------------------------------------------------------------------------------------------------
// DiTBlock

DiTBlockImpl::DiTBlockImpl(const DiTBlockOptions& options_) : options(options_) { reset(); }

void DiTBlockImpl::reset() {
  const auto& o = options;
  const int64_t d = o.dim(), cond = o.cond_dim() > 0 ? o.cond_dim() : d;
  adaln = register_module("adaln", nn::AdaLNModulation(nn::AdaLNModulationOptions(cond, d, 9)));
  self_attn = register_module("self_attn", nn::Attention(nn::AttentionOptions(d, o.num_heads(), o.head_dim())));
  cross_attn = register_module(
      "cross_attn", nn::Attention(nn::AttentionOptions(d, o.num_heads(), o.head_dim()).context_dim(o.text_dim())));
  ffn = register_module("ffn", nn::FeedForward(nn::FeedForwardOptions(d, o.ffn_mult())));
}

at::Tensor DiTBlockImpl::forward(const at::Tensor& x, const at::Tensor& cond, const at::Tensor& context,
                                 const at::Tensor& context_mask) {
  check_shape(x, {-1, -1, options.dim()}, "DiT block tokens");
  const auto m = adaln(cond);  // shift/scale/gate for self-attention, cross-attention, FFN
  // adaLN-Zero: every sub-layer sees modulated normalised tokens and is gated by the time embedding.
  at::Tensor h = x + m[2].unsqueeze(1) * self_attn(nn::modulate(layer_norm(x), m[0], m[1]));
  h = h + m[5].unsqueeze(1) * cross_attn(nn::modulate(layer_norm(h), m[3], m[4]), context, context_mask);
  return h + m[8].unsqueeze(1) * ffn(nn::modulate(layer_norm(h), m[6], m[7]));
}

// ---------------------------------------------------------------------------------------------------------------
// Options

VideoDiTOptions VideoDiTOptions::from(const core::Config& cfg, bool with_memory) {
  VideoDiTOptions o;
  const auto ae = ImageAutoencoderOptions::from(cfg);
  o.shape.context_frames = cfg.get<int64_t>("dit.context_frames");
  o.shape.future_frames = cfg.get<int64_t>("dit.future_frames");
  o.shape.channels = ae.latent_channels();
  o.shape.height = o.shape.width = ae.latent_size();
  o.patch_size = cfg.get<int64_t>("dit.patch_size");
  o.dim = cfg.get<int64_t>("dit.dim");
  o.depth = cfg.get<int64_t>("dit.depth");
  o.num_heads = cfg.get<int64_t>("dit.num_heads");
  o.head_dim = cfg.get<int64_t>("dit.head_dim");
  o.ffn_mult = cfg.get<int64_t>("dit.ffn_mult");
  o.feature_t = cfg.get<double>("dit.feature_t");
  o.text_dim = cfg.get<int64_t>("text_encoder.token_dim");
  // d is this backbone's ([memory.dit] wins over [recap]).
  o.memory_dim =
      with_memory ? memory::backbone_memory_size(cfg, "dit", "recap.dim", cfg.get<int64_t>("recap.dim")) : 0;
  o.flow.time_sampling = cfg.get<std::string>("flow.time_sampling");
  o.flow.logit_mean = cfg.get<double>("flow.logit_mean");
  o.flow.logit_std = cfg.get<double>("flow.logit_std");
  o.flow.num_steps = cfg.get<int64_t>("flow.num_steps");
  o.validate();
  return o;
}

void VideoDiTOptions::validate() const {
  const auto& s = shape;
  if (s.context_frames < 1 || s.future_frames < 1 || s.channels < 1 || s.height < 1 || s.width < 1)
    throw Error("dit: context_frames, future_frames and the latent shape must be positive");
  if (patch_size <= 0 || dim < 12 || dim % 2 || depth <= 0 || num_heads <= 0 || head_dim <= 0 || ffn_mult <= 0 ||
      text_dim <= 0 || memory_dim < 0)
    throw Error("dit: patch_size, dim (even, ≥ 12), depth, num_heads, head_dim, ffn_mult, text_dim must be positive");
  if (s.height % patch_size || s.width % patch_size)
    throw Error("dit.patch_size " + std::to_string(patch_size) + " does not divide the latent size " +
                std::to_string(s.height) + "×" + std::to_string(s.width));
  flow.validate();
  if (!(feature_t > 0 && feature_t < 1)) throw Error("dit.feature_t must lie in (0, 1)");
}

// ---------------------------------------------------------------------------------------------------------------
// VideoDiT

VideoDiTImpl::VideoDiTImpl(const VideoDiTOptions& options_) : options(options_) { reset(); }

void VideoDiTImpl::reset() {
  options.validate();
  const auto& o = options;
  const auto& s = o.shape;
  const int64_t p2 = o.patch_size * o.patch_size, f = s.context_frames + s.future_frames;
  patch_embed = register_module("patch_embed", torch::nn::Linear((2 * s.channels + 1) * p2, o.dim));
  time_embed = register_module("time_embed", nn::TimestepEmbedding(nn::TimestepEmbeddingOptions(kTimeFreqDim, o.dim)));
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.depth; ++i)
    blocks->push_back(DiTBlock(DiTBlockOptions(o.dim, o.text_dim, o.num_heads, o.head_dim).ffn_mult(o.ffn_mult)));
  final_adaln = register_module("final_adaln", nn::AdaLNModulation(nn::AdaLNModulationOptions(o.dim, o.dim, 2)));
  final_proj = register_module("final_proj", torch::nn::Linear(o.dim, p2 * s.channels));
  {
    torch::NoGradGuard no_grad;
    final_proj->weight.zero_();
    final_proj->bias.zero_();
  }
  if (o.memory_dim > 0) mem_proj = register_module("mem_proj", torch::nn::Linear(o.memory_dim, o.text_dim));
  pos_embed = register_buffer(
      "pos_embed", position_codes(f, s.height / o.patch_size, s.width / o.patch_size, o.dim));
}

at::Tensor VideoDiTImpl::assemble_inputs(const at::Tensor& context, const at::Tensor& future) const {
  const auto& s = options.shape;
  check_shape(context, {-1, s.context_frames, s.channels, s.height, s.width}, "context latents");
  check_shape(future, {context.size(0), s.future_frames, s.channels, s.height, s.width}, "future latents");
  const int64_t b = context.size(0);
  const at::Tensor ctx = torch::cat({torch::zeros_like(context), context,
                                     torch::ones({b, s.context_frames, 1, s.height, s.width}, context.options())}, 2);
  const at::Tensor fut = torch::cat({future, torch::zeros_like(future),
                                     torch::zeros({b, s.future_frames, 1, s.height, s.width}, context.options())}, 2);
  return torch::cat({ctx, fut}, 1);
}

std::pair<at::Tensor, at::Tensor> VideoDiTImpl::conditioning_tokens(const VideoConditioning& cond) {
  const at::Tensor& text = cond.text_tokens;
  check_shape(text, {-1, -1, options.text_dim}, "text tokens");
  const int64_t b = text.size(0);
  at::Tensor mask = cond.text_mask.defined()
                        ? cond.text_mask.to(torch::kBool)
                        : torch::ones({b, text.size(1)}, text.options().dtype(torch::kBool));
  check_shape(mask, {b, text.size(1)}, "text mask");
  if (!has_memory() || !cond.memory.defined()) return {text, mask};
  // Pathway 1 for the DiT: C = [C_text ; mem_proj(G)], masked memory rows are never attended to.
  check_shape(cond.memory, {b, -1, options.memory_dim}, "memory tokens G");
  const int64_t k = cond.memory.size(1);
  const at::Tensor mmask = cond.memory_mask.defined()
                               ? cond.memory_mask.to(torch::kBool)
                               : torch::ones({b, k}, mask.options());
  check_shape(mmask, {b, k}, "memory mask");
  return {torch::cat({text, nn::linear(mem_proj, cond.memory)}, 1), torch::cat({mask, mmask}, 1)};
}

DiTPass VideoDiTImpl::forward(const at::Tensor& inputs, const at::Tensor& t, const VideoConditioning& cond) {
  const auto& o = options;
  const auto& s = o.shape;
  const int64_t f = s.context_frames + s.future_frames, p = o.patch_size, cin = 2 * s.channels + 1;
  check_shape(inputs, {-1, f, cin, s.height, s.width}, "DiT inputs");
  const int64_t b = inputs.size(0), gh = s.height / p, gw = s.width / p;
  check_shape(t, {b}, "flow time t");
  // Patchify: [B, F, cin, h, w] → [B, F·gh·gw, cin·p²].
  at::Tensor x = inputs.view({b, f, cin, gh, p, gw, p}).permute({0, 1, 3, 5, 2, 4, 6}).reshape({b, f * gh * gw, cin * p * p});
  x = nn::linear(patch_embed, x) + pos_embed.unsqueeze(0);
  const at::Tensor cond_vec = time_embed(1000.0 * t);
  const auto [context, mask] = conditioning_tokens(cond);
  DiTPass pass;
  for (const auto& m : *blocks) {
    x = m->as<DiTBlockImpl>()->forward(x, cond_vec, context, mask);
    pass.hidden.push_back(x);
  }
  const auto mod = final_adaln(cond_vec);
  x = nn::linear(final_proj, nn::modulate(layer_norm(x), mod[0], mod[1]));  // [B, N, p²·C]
  // Unpatchify.
  pass.out = x.view({b, f, gh, gw, s.channels, p, p}).permute({0, 1, 4, 2, 5, 3, 6}).reshape({b, f, s.channels, s.height, s.width});
  return pass;
}

at::Tensor VideoDiTImpl::velocity(const at::Tensor& context, const at::Tensor& x, const at::Tensor& t,
                                  const VideoConditioning& cond) {
  const DiTPass pass = forward(assemble_inputs(context, x), t, cond);
  return pass.out.narrow(1, options.shape.context_frames, options.shape.future_frames);
}

at::Tensor VideoDiTImpl::denoise(const at::Tensor& context, const at::Tensor& x, const at::Tensor& t,
                                 const VideoConditioning& cond) {
  return diffusion::flow_denoised(x, velocity(context, x, t, cond), t);
}

VideoLoss VideoDiTImpl::loss(const at::Tensor& context, const at::Tensor& future, const VideoConditioning& cond,
                             const NoiseDraw& draw) {
  const int64_t b = future.size(0);
  const at::Tensor t = draw.level.defined() ? draw.level.to(future.options())
                                            : diffusion::sample_flow_time(b, options.flow).to(future.device());
  const at::Tensor noise =
      draw.noise.defined() ? draw.noise : core::shard_randn(future.sizes(), c10::nullopt, future.options());
  check_shape(noise, future.sizes().vec(), "loss noise");
  const at::Tensor xt = diffusion::flow_interpolate(future, noise, t);
  const at::Tensor v = velocity(context, xt, t, cond);
  const at::Tensor per_sample = (v - diffusion::flow_velocity_target(future, noise)).pow(2).flatten(1).mean(1);
  const at::Tensor mse = (diffusion::flow_denoised(xt, v, t) - future).pow(2).mean();
  return {per_sample.mean(), mse.detach(), per_sample.detach()};
}

at::Tensor VideoDiTImpl::sample(const at::Tensor& context, const VideoConditioning& cond, const SampleOptions& so) {
  torch::NoGradGuard no_grad;
  const auto& s = options.shape;
  const int64_t steps = so.num_steps > 0 ? so.num_steps : options.flow.num_steps;
  auto gen = at::detail::createCPUGenerator(so.seed);
  const at::Tensor noise = torch::randn({context.size(0), s.future_frames, s.channels, s.height, s.width}, gen,
                                        torch::kFloat).to(context.device());
  diffusion::VelocityField v = [&](const at::Tensor& x, const at::Tensor& t) { return velocity(context, x, t, cond); };
  return diffusion::sample_flow_euler(v, noise, steps);
}

BackboneFeatures VideoDiTImpl::features_from_noise(const at::Tensor& context, const VideoConditioning& cond,
                                                   const at::Tensor& eps, std::optional<double> t_opt) {
  const auto& s = options.shape;
  check_shape(context, {-1, s.context_frames, s.channels, s.height, s.width}, "context latents");
  const int64_t b = context.size(0), f = s.context_frames + s.future_frames;
  check_shape(eps, {b, s.future_frames, s.channels, s.height, s.width}, "feature noise [B, H_v, C, h, w]");
  const double t = t_opt.value_or(options.feature_t);
  // The last context frame held still, moved to time t along the flow.
  const at::Tensor x = (1.0 - t) * context.narrow(1, s.context_frames - 1, 1).expand_as(eps) + t * eps;
  const DiTPass pass = forward(assemble_inputs(context, x), torch::full({b}, t, context.options()), cond);
  BackboneFeatures out;
  out.layer_tokens = pass.hidden;
  out.frame_tokens = pass.hidden.back().view({b, f, options.patches_per_frame(), options.dim});
  out.pooled = pass.hidden.back().mean(1);
  return out;
}

FeatureDims VideoDiTImpl::feature_dims() const {
  const auto& s = options.shape;
  FeatureDims d;
  d.num_frames = s.context_frames + s.future_frames;
  d.tokens_per_frame = options.patches_per_frame();
  d.token_dim = options.dim;
  d.pooled_dim = options.dim;
  d.layer_num_tokens.assign(options.depth, d.num_frames * d.tokens_per_frame);
  d.layer_dims.assign(options.depth, options.dim);
  return d;
}

std::vector<std::string> VideoDiTImpl::memory_parameter_names() {
  std::vector<std::string> names;
  for (const auto& p : named_parameters())
    if (p.key().rfind("mem_proj.", 0) == 0) names.push_back(p.key());
  return names;
}

std::vector<at::Tensor> VideoDiTImpl::memory_parameters() {
  std::vector<at::Tensor> out;
  if (mem_proj) out = {mem_proj->weight, mem_proj->bias};
  return out;
}

std::pair<int64_t, int64_t> dit_parameter_count(const VideoDiTOptions& o) {
  o.validate();
  auto linear = [](int64_t i, int64_t n, bool bias = true) { return i * n + (bias ? n : 0); };
  const int64_t d = o.dim, inner = o.num_heads * o.head_dim, p2 = o.patch_size * o.patch_size, C = o.shape.channels;
  const int64_t block = linear(d, 9 * d) + (3 * d * inner + inner * d) + (d * inner + 2 * o.text_dim * inner + inner * d) +
                        linear(d, o.ffn_mult * d) + linear(o.ffn_mult * d, d);
  const int64_t mem = o.memory_dim > 0 ? linear(o.memory_dim, o.text_dim) : 0;
  const int64_t total = linear((2 * C + 1) * p2, d) + linear(kTimeFreqDim, d) + linear(d, d) + o.depth * block +
                        linear(d, 2 * d) + linear(d, p2 * C) + mem;
  return {total, mem};
}

}  // namespace mvam::backbone
