#include "memoryvam/backbone/video_unet.h"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/diffusion/sampling.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::backbone {

namespace {

// One UNet level: ResBlocks, optional SpatioTemporalBlocks after each, and an optional resampling conv.
class UNetLevelImpl : public torch::nn::Cloneable<UNetLevelImpl> {
 public:
  UNetLevelImpl() { reset(); }
  void reset() override {
    res = register_module("res", torch::nn::ModuleList());
    attn = register_module("attn", torch::nn::ModuleList());
  }
  void set_resample(int64_t channels, int64_t stride, const char* name) {
    resample = register_module(name, torch::nn::Conv2d(torch::nn::Conv2dOptions(channels, channels, 3).stride(stride).padding(1)));
  }
  torch::nn::ModuleList res{nullptr}, attn{nullptr};
  torch::nn::Conv2d resample{nullptr};
};
TORCH_MODULE(UNetLevel);

int64_t level_head_dim(const VideoUNetOptions& o, int64_t channels) {
  return o.head_dim > 0 ? o.head_dim : channels / o.num_heads;
}

SpatioTemporalBlockOptions block_options(const VideoUNetOptions& o, int64_t channels) {
  return SpatioTemporalBlockOptions(channels, o.text_dim, o.num_heads, level_head_dim(o, channels))
      .memory_dim(o.memory_dim)
      .memory_scale(o.memory_scale)
      .ffn_mult(o.ffn_mult)
      .max_groups(o.max_groups);
}

bool has_attention(const VideoUNetOptions& o, int64_t level) {
  return std::find(o.attention_levels.begin(), o.attention_levels.end(), level) != o.attention_levels.end();
}

// Expands a per-clip tensor [B, ...] to per-frame rows [B·F, ...].
at::Tensor per_frame(const at::Tensor& t, int64_t frames) { return t.repeat_interleave(frames, 0); }

}  // namespace

// ---------------------------------------------------------------------------------------------------------------
// SpatioTemporalBlock

SpatioTemporalBlockImpl::SpatioTemporalBlockImpl(const SpatioTemporalBlockOptions& options_) : options(options_) {
  reset();
}

void SpatioTemporalBlockImpl::reset() {
  const auto& o = options;
  const int64_t c = o.channels();
  norm = register_module("norm", torch::nn::GroupNorm(group_count(c, o.max_groups()), c));
  proj_in = register_module("proj_in", torch::nn::Linear(c, c));
  spatial_norm = register_module("spatial_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})));
  spatial_attn = register_module("spatial_attn", nn::Attention(nn::AttentionOptions(c, o.num_heads(), o.head_dim())));
  cross_norm = register_module("cross_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})));
  cross_attn = register_module(
      "cross_attn", DecoupledCrossAttention(DecoupledCrossAttentionOptions(c, o.text_dim(), o.num_heads(), o.head_dim())
                                                .memory_dim(o.memory_dim())
                                                .memory_scale(o.memory_scale())));
  ffn_norm = register_module("ffn_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})));
  ffn = register_module("ffn", nn::FeedForward(nn::FeedForwardOptions(c, o.ffn_mult())));
  temporal_norm = register_module("temporal_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})));
  temporal_attn = register_module("temporal_attn", nn::Attention(nn::AttentionOptions(c, o.num_heads(), o.head_dim())));
  proj_out = register_module("proj_out", torch::nn::Linear(c, c));
}

at::Tensor SpatioTemporalBlockImpl::forward(const at::Tensor& x, int64_t num_frames, const VideoConditioning& cond) {
  const int64_t c = options.channels();
  check_shape(x, {-1, c, -1, -1}, "SpatioTemporalBlock input");
  const int64_t bf = x.size(0), hh = x.size(2), ww = x.size(3), hw = hh * ww, f = num_frames;
  if (bf % f) throw Error("SpatioTemporalBlock: batch·frames " + std::to_string(bf) + " is not a multiple of " + std::to_string(f));
  const int64_t b = bf / f;
  // Tokens per frame: [B·F, h·w, C].
  at::Tensor h = nn::linear(proj_in, norm(x).flatten(2).transpose(1, 2));
  // Spatial self-attention within each frame.
  h = h + spatial_attn(spatial_norm(h));
  // Text (and memory) cross-attention: every token of a clip attends to the same conditioning, so the frames of a
  // clip are queried together and the text/memory keys are projected once per clip.
  at::Tensor clip = h.reshape({b, f * hw, c});
  clip = clip + cross_attn(cross_norm(clip), cond.text_tokens, cond.text_mask, cond.memory, cond.memory_mask);
  clip = clip + ffn(ffn_norm(clip));
  // Temporal self-attention across the F frames at each position, with sinusoidal frame codes.
  at::Tensor t = clip.view({b, f, hw, c}).permute({0, 2, 1, 3}).reshape({b * hw, f, c});
  const at::Tensor frame_code = nn::sinusoidal_embedding(torch::arange(f, t.options()), c).unsqueeze(0);
  t = t + temporal_attn(temporal_norm(t) + frame_code);
  h = t.view({b, hw, f, c}).permute({0, 2, 1, 3}).reshape({bf, hw, c});
  return x + nn::linear(proj_out, h).transpose(1, 2).reshape({bf, c, hh, ww});
}

// ---------------------------------------------------------------------------------------------------------------
// Options

VideoUNetOptions VideoUNetOptions::from(const core::Config& cfg, bool with_memory) {
  VideoUNetOptions o;
  const auto ae = ImageAutoencoderOptions::from(cfg);
  o.shape.context_frames = cfg.get<int64_t>("unet.context_frames");
  o.shape.future_frames = cfg.get<int64_t>("unet.future_frames");
  o.shape.channels = ae.latent_channels();
  o.shape.height = o.shape.width = ae.latent_size();
  o.base_channels = cfg.get<int64_t>("unet.base_channels");
  o.channel_mult = cfg.get<std::vector<int64_t>>("unet.channel_mult");
  o.num_res_blocks = cfg.get<int64_t>("unet.num_res_blocks");
  o.attention_levels = cfg.get<std::vector<int64_t>>("unet.attention_levels");
  o.num_heads = cfg.get<int64_t>("unet.num_heads");
  o.head_dim = cfg.get<int64_t>("unet.head_dim");
  o.ffn_mult = cfg.get<int64_t>("unet.ffn_mult");
  o.memory_scale = cfg.get<double>("unet.memory_scale");
  o.feature_sigma = cfg.get<double>("unet.feature_sigma");
  o.text_dim = cfg.get<int64_t>("text_encoder.token_dim");
  // d is this backbone's ([memory.unet] wins over [recap]).
  o.memory_dim =
      with_memory ? memory::backbone_memory_size(cfg, "unet", "recap.dim", cfg.get<int64_t>("recap.dim")) : 0;
  auto& e = o.edm;
  e.sigma_data = cfg.get<double>("edm.sigma_data");
  e.p_mean = cfg.get<double>("edm.p_mean");
  e.p_std = cfg.get<double>("edm.p_std");
  e.sigma_min = cfg.get<double>("edm.sigma_min");
  e.sigma_max = cfg.get<double>("edm.sigma_max");
  e.rho = cfg.get<double>("edm.rho");
  e.num_steps = cfg.get<int64_t>("edm.num_steps");
  e.sampler = cfg.get<std::string>("edm.sampler");
  o.validate();
  return o;
}

void VideoUNetOptions::validate() const {
  const auto& s = shape;
  if (s.context_frames < 1 || s.future_frames < 1 || s.channels < 1 || s.height < 1 || s.width < 1)
    throw Error("unet: context_frames, future_frames and the latent shape must be positive");
  if (base_channels <= 0 || num_res_blocks <= 0 || num_heads <= 0 || head_dim < 0 || ffn_mult <= 0 || text_dim <= 0 ||
      memory_dim < 0)
    throw Error("unet: base_channels, num_res_blocks, num_heads, ffn_mult, text_dim must be positive");
  if (channel_mult.empty()) throw Error("unet.channel_mult must list at least one level");
  const int64_t down = int64_t{1} << (channel_mult.size() - 1);
  if (s.height % down || s.width % down)
    throw Error("unet: latent size " + std::to_string(s.height) + "×" + std::to_string(s.width) +
                " is not divisible by 2^(levels−1) = " + std::to_string(down) + "; use fewer unet.channel_mult levels");
  for (int64_t l : attention_levels)
    if (l < 0 || l >= static_cast<int64_t>(channel_mult.size()))
      throw Error("unet.attention_levels: level " + std::to_string(l) + " does not exist");
  if (head_dim == 0)
    for (int64_t m : channel_mult)
      if ((base_channels * m) % num_heads) throw Error("unet: channels must be divisible by num_heads when head_dim = 0");
  if (base_channels % 2) throw Error("unet.base_channels must be even (timestep embedding)");
  edm.validate();
  if (!(feature_sigma > 0)) throw Error("unet.feature_sigma must be positive");
}

// ---------------------------------------------------------------------------------------------------------------
// VideoUNet

VideoUNetImpl::VideoUNetImpl(const VideoUNetOptions& options_)
    : options(options_), precond(options_.edm.sigma_data) {
  reset();
}

void VideoUNetImpl::reset() {
  options.validate();
  const auto& o = options;
  const int64_t c0 = o.base_channels, C = o.shape.channels, E = o.time_embed_dim();
  const int64_t levels = static_cast<int64_t>(o.channel_mult.size());
  conv_in = register_module("conv_in", torch::nn::Conv2d(torch::nn::Conv2dOptions(2 * C + 1, c0, 3).padding(1)));
  time_embed = register_module("time_embed", nn::TimestepEmbedding(nn::TimestepEmbeddingOptions(c0, E)));
  auto res = [&](int64_t i, int64_t out) { return ResBlock(ResBlockOptions(i, out).emb_dim(E).max_groups(o.max_groups)); };
  // Encoder: the channel count of every stored skip, in order (Stable Diffusion's input_block_chans).
  std::vector<int64_t> skips{c0};
  down = register_module("down", torch::nn::ModuleList());
  int64_t ch = c0;
  for (int64_t i = 0; i < levels; ++i) {
    UNetLevel level;
    const int64_t ci = c0 * o.channel_mult[i];
    for (int64_t j = 0; j < o.num_res_blocks; ++j) {
      level->res->push_back(res(ch, ci));
      if (has_attention(o, i)) level->attn->push_back(SpatioTemporalBlock(block_options(o, ci)));
      ch = ci;
      skips.push_back(ch);
    }
    if (i + 1 < levels) {
      level->set_resample(ch, 2, "downsample");
      skips.push_back(ch);
    }
    down->push_back(level);
  }
  mid_res1 = register_module("mid_res1", res(ch, ch));
  mid_attn = register_module("mid_attn", SpatioTemporalBlock(block_options(o, ch)));
  mid_res2 = register_module("mid_res2", res(ch, ch));
  // Decoder: num_res_blocks + 1 ResBlocks per level, each eating one skip; upsampling after all but the finest.
  up = register_module("up", torch::nn::ModuleList());
  for (int64_t i = levels - 1; i >= 0; --i) {
    UNetLevel level;
    const int64_t ci = c0 * o.channel_mult[i];
    for (int64_t j = 0; j <= o.num_res_blocks; ++j) {
      const int64_t skip = skips.back();
      skips.pop_back();
      level->res->push_back(res(ch + skip, ci));
      if (has_attention(o, i)) level->attn->push_back(SpatioTemporalBlock(block_options(o, ci)));
      ch = ci;
    }
    if (i > 0) level->set_resample(ch, 1, "upsample");
    up->push_back(level);
  }
  norm_out = register_module("norm_out", torch::nn::GroupNorm(group_count(c0, o.max_groups), c0));
  conv_out = register_module("conv_out", torch::nn::Conv2d(torch::nn::Conv2dOptions(c0, C, 3).padding(1)));
}

void VideoUNetImpl::check_clip(const at::Tensor& context, const at::Tensor& future, const char* future_name) const {
  const auto& s = options.shape;
  check_shape(context, {-1, s.context_frames, s.channels, s.height, s.width}, "context latents");
  check_shape(future, {context.size(0), s.future_frames, s.channels, s.height, s.width}, future_name);
}

at::Tensor VideoUNetImpl::assemble_inputs(const at::Tensor& context, const at::Tensor& future_scaled) const {
  check_clip(context, future_scaled, "future latents");
  const int64_t b = context.size(0);
  const auto& s = options.shape;
  // Context frames: [0 ; latent/σ_data ; 1]; future frames: [c_in·x ; 0 ; 0].
  const at::Tensor zc = torch::zeros_like(context), zf = torch::zeros_like(future_scaled);
  const at::Tensor ctx = torch::cat({zc, context / options.edm.sigma_data,
                                     torch::ones({b, s.context_frames, 1, s.height, s.width}, context.options())}, 2);
  const at::Tensor fut = torch::cat({future_scaled, zf,
                                     torch::zeros({b, s.future_frames, 1, s.height, s.width}, context.options())}, 2);
  return torch::cat({ctx, fut}, 1);
}

UNetPass VideoUNetImpl::forward(const at::Tensor& inputs, const at::Tensor& c_noise, const VideoConditioning& cond) {
  const auto& s = options.shape;
  const int64_t f = s.context_frames + s.future_frames;
  check_shape(inputs, {-1, f, 2 * s.channels + 1, s.height, s.width}, "UNet inputs");
  const int64_t b = inputs.size(0);
  check_shape(c_noise, {b}, "c_noise");
  check_shape(cond.text_tokens, {b, -1, options.text_dim}, "text tokens");
  if (cond.text_mask.defined()) check_shape(cond.text_mask, {b, cond.text_tokens.size(1)}, "text mask");
  if (cond.memory.defined() && has_memory()) check_shape(cond.memory, {b, -1, options.memory_dim}, "memory tokens G");

  // Noise-level embedding, one row per frame.
  const at::Tensor emb = per_frame(time_embed(100.0 * c_noise), f);
  at::Tensor h = conv_in(inputs.flatten(0, 1));
  std::vector<at::Tensor> hs{h};
  // Encoder.
  for (const auto& m : *down) {
    auto* level = m->as<UNetLevelImpl>();
    for (size_t j = 0; j < level->res->size(); ++j) {
      h = level->res[j]->as<ResBlockImpl>()->forward(h, emb);
      if (!level->attn->is_empty()) h = level->attn[j]->as<SpatioTemporalBlockImpl>()->forward(h, f, cond);
      hs.push_back(h);
    }
    if (level->resample) {
      h = level->resample(h);
      hs.push_back(h);
    }
  }
  // Middle.
  h = mid_res2(mid_attn(mid_res1(h, emb), f, cond), emb);
  UNetPass pass;
  pass.mid = h;
  // Decoder with skip connections.
  for (const auto& m : *up) {
    auto* level = m->as<UNetLevelImpl>();
    for (size_t j = 0; j < level->res->size(); ++j) {
      h = torch::cat({h, hs.back()}, 1);
      hs.pop_back();
      h = level->res[j]->as<ResBlockImpl>()->forward(h, emb);
      if (!level->attn->is_empty()) h = level->attn[j]->as<SpatioTemporalBlockImpl>()->forward(h, f, cond);
    }
    pass.up_maps.push_back(h);
    if (level->resample) h = level->resample(h.repeat_interleave(2, 2).repeat_interleave(2, 3));  // nearest ×2, conv
  }
  h = conv_out(torch::silu(norm_out(h)));
  pass.out = h.view({b, f, s.channels, s.height, s.width});
  return pass;
}

void VideoUNetImpl::set_memory_scale(double scale) {
  options.memory_scale = scale;
  for (auto& m : modules(/*include_self=*/false))
    if (auto* a = m->as<DecoupledCrossAttentionImpl>()) a->options.memory_scale(scale);
}

std::vector<std::string> VideoUNetImpl::memory_parameter_names() {
  std::vector<std::string> names;
  for (const auto& p : named_parameters())
    if (p.key().find("to_k_mem") != std::string::npos || p.key().find("to_v_mem") != std::string::npos)
      names.push_back(p.key());
  return names;
}

std::vector<at::Tensor> VideoUNetImpl::memory_parameters() {
  std::vector<at::Tensor> out;
  const auto params = named_parameters();
  for (const auto& n : memory_parameter_names()) out.push_back(params[n]);
  return out;
}

void VideoUNetImpl::init_memory_from_text() {
  for (auto& m : modules(false))
    if (auto* a = m->as<DecoupledCrossAttentionImpl>()) a->init_memory_from_text();
}

at::Tensor VideoUNetImpl::denoise(const at::Tensor& context, const at::Tensor& x, const at::Tensor& sigma,
                                  const VideoConditioning& cond) {
  check_clip(context, x, "noisy future latents");
  check_shape(sigma, {x.size(0)}, "sigma");
  const auto c = precond.coefficients(sigma);
  const at::Tensor scaled = diffusion::expand_like(c.in, x) * x;
  const UNetPass pass = forward(assemble_inputs(context, scaled), c.noise, cond);
  const at::Tensor raw = pass.out.narrow(1, options.shape.context_frames, options.shape.future_frames);
  return diffusion::expand_like(c.skip, x) * x + diffusion::expand_like(c.out, x) * raw;
}

VideoLoss VideoUNetImpl::loss(const at::Tensor& context, const at::Tensor& future, const VideoConditioning& cond,
                              const NoiseDraw& draw) {
  check_clip(context, future, "future latents");
  const int64_t b = future.size(0);
  // σ ~ log-normal(P_mean, P_std) and x = x0 + σ·ε (EDM), unless the caller fixed them.
  const at::Tensor sigma = draw.level.defined()
                               ? draw.level.to(future.options())
                               : diffusion::sample_log_normal_sigma(b, options.edm.p_mean, options.edm.p_std).to(future.device());
  const at::Tensor noise =
      draw.noise.defined() ? draw.noise : core::shard_randn(future.sizes(), c10::nullopt, future.options());
  check_shape(noise, future.sizes().vec(), "loss noise");
  const at::Tensor x = future + diffusion::expand_like(sigma, future) * noise;
  const at::Tensor denoised = denoise(context, x, sigma, cond);
  const at::Tensor sq = (denoised - future).pow(2).flatten(1).mean(1);  // [B]
  const at::Tensor per_sample = precond.loss_weight(sigma) * sq;
  return {per_sample.mean(), sq.mean().detach(), per_sample.detach()};
}

at::Tensor VideoUNetImpl::sample(const at::Tensor& context, const VideoConditioning& cond, const SampleOptions& so) {
  torch::NoGradGuard no_grad;
  const auto& s = options.shape;
  const auto& e = options.edm;
  const int64_t steps = so.num_steps > 0 ? so.num_steps : e.num_steps;
  const auto kind = diffusion::parse_edm_sampler(so.sampler.empty() ? e.sampler : so.sampler, "sample options sampler");
  const at::Tensor sigmas = kind == diffusion::EdmSampler::kDdim
                                ? diffusion::exponential_sigmas(steps, e.sigma_min, e.sigma_max)
                                : diffusion::karras_sigmas(steps, e.sigma_min, e.sigma_max, e.rho);
  auto gen = at::detail::createCPUGenerator(so.seed);
  const at::Tensor noise = torch::randn({context.size(0), s.future_frames, s.channels, s.height, s.width}, gen,
                                        torch::kFloat).to(context.device());
  diffusion::Denoiser d = [&](const at::Tensor& x, const at::Tensor& sigma) { return denoise(context, x, sigma, cond); };
  return diffusion::sample_edm(d, noise * e.sigma_max, sigmas, kind);
}

BackboneFeatures VideoUNetImpl::features_from_noise(const at::Tensor& context, const VideoConditioning& cond,
                                                    const at::Tensor& eps, std::optional<double> sigma_opt) {
  const auto& s = options.shape;
  check_shape(context, {-1, s.context_frames, s.channels, s.height, s.width}, "context latents");
  const int64_t b = context.size(0), f = s.context_frames + s.future_frames;
  check_shape(eps, {b, s.future_frames, s.channels, s.height, s.width}, "feature noise [B, H_v, C, h, w]");
  const double sigma = sigma_opt.value_or(options.feature_sigma);
  // The future is unknown: the last context frame held still, noised to σ (in-distribution for the network).
  const at::Tensor x = context.narrow(1, s.context_frames - 1, 1).expand_as(eps) + sigma * eps;
  const at::Tensor sig = torch::full({b}, sigma, context.options());
  const auto c = precond.coefficients(sig);
  const UNetPass pass = forward(assemble_inputs(context, diffusion::expand_like(c.in, x) * x), c.noise, cond);

  BackboneFeatures out;
  const int64_t gh = pass.up_maps.front().size(2), gw = pass.up_maps.front().size(3);
  std::vector<at::Tensor> pooled_maps;
  for (const auto& m : pass.up_maps) {
    out.layer_tokens.push_back(m.view({b, f, m.size(1), -1}).permute({0, 1, 3, 2}).reshape({b, -1, m.size(1)}));
    pooled_maps.push_back(m.size(2) == gh ? m : torch::adaptive_avg_pool2d(m, {gh, gw}));
  }
  // Per-frame tokens: every decoder level pooled to the coarsest grid, channels concatenated.
  const at::Tensor cat = torch::cat(pooled_maps, 1);  // [B·F, D_vis, gh, gw]
  out.frame_tokens = cat.view({b, f, cat.size(1), gh * gw}).transpose(2, 3).contiguous();
  out.pooled = pass.mid.view({b, f, pass.mid.size(1), -1}).mean({1, 3});
  return out;
}

FeatureDims VideoUNetImpl::feature_dims() const {
  const auto& o = options;
  const auto& s = o.shape;
  FeatureDims d;
  d.num_frames = s.context_frames + s.future_frames;
  const int64_t levels = static_cast<int64_t>(o.channel_mult.size());
  const int64_t coarse = (s.height >> (levels - 1)) * (s.width >> (levels - 1));
  d.tokens_per_frame = coarse;
  for (int64_t i = levels - 1; i >= 0; --i) {
    const int64_t ci = o.base_channels * o.channel_mult[i];
    d.token_dim += ci;
    d.layer_dims.push_back(ci);
    d.layer_num_tokens.push_back(d.num_frames * (s.height >> i) * (s.width >> i));
  }
  d.pooled_dim = o.base_channels * o.channel_mult.back();
  return d;
}

// ---------------------------------------------------------------------------------------------------------------
// Analytic parameter count (mirrors reset()).

namespace {
int64_t linear(int64_t in, int64_t out, bool bias = true) { return in * out + (bias ? out : 0); }
int64_t conv3(int64_t in, int64_t out) { return in * out * 9 + out; }

std::pair<int64_t, int64_t> block_count(const SpatioTemporalBlockOptions& o) {
  const int64_t c = o.channels(), inner = o.num_heads() * o.head_dim(), m = o.ffn_mult() * c;
  const int64_t attn = 3 * c * inner + inner * c;  // q, k, v, out without biases
  const int64_t mem = 2 * o.memory_dim() * inner;
  const int64_t cross = c * inner + 2 * o.text_dim() * inner + linear(inner, c) + mem;
  const int64_t total = 2 * c + 2 * linear(c, c) + 4 * 2 * c + 2 * attn + cross + linear(c, m) + linear(m, c);
  return {total, mem};
}
}  // namespace

std::pair<int64_t, int64_t> unet_parameter_count(const VideoUNetOptions& o) {
  o.validate();
  const int64_t c0 = o.base_channels, C = o.shape.channels, E = o.time_embed_dim();
  const int64_t levels = static_cast<int64_t>(o.channel_mult.size());
  int64_t total = conv3(2 * C + 1, c0) + linear(c0, E) + linear(E, E), mem = 0;
  auto res = [&](int64_t i, int64_t out) {
    return res_block_parameter_count(ResBlockOptions(i, out).emb_dim(E).max_groups(o.max_groups));
  };
  auto attn = [&](int64_t ch) {
    const auto [t, m] = block_count(block_options(o, ch));
    total += t;
    mem += m;
  };
  std::vector<int64_t> skips{c0};
  int64_t ch = c0;
  for (int64_t i = 0; i < levels; ++i) {
    const int64_t ci = c0 * o.channel_mult[i];
    for (int64_t j = 0; j < o.num_res_blocks; ++j) {
      total += res(ch, ci);
      if (has_attention(o, i)) attn(ci);
      ch = ci;
      skips.push_back(ch);
    }
    if (i + 1 < levels) {
      total += conv3(ch, ch);
      skips.push_back(ch);
    }
  }
  total += 2 * res(ch, ch);
  attn(ch);
  for (int64_t i = levels - 1; i >= 0; --i) {
    const int64_t ci = c0 * o.channel_mult[i];
    for (int64_t j = 0; j <= o.num_res_blocks; ++j) {
      total += res(ch + skips.back(), ci);
      skips.pop_back();
      if (has_attention(o, i)) attn(ci);
      ch = ci;
    }
    if (i > 0) total += conv3(ch, ch);
  }
  total += 2 * c0 + conv3(c0, C);
  return {total, mem};
}

}  // namespace mvam::backbone
