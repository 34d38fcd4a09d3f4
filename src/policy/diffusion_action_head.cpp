#include "memoryvam/policy/diffusion_action_head.h"

#include <cmath>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/diffusion/edm.h"
#include "memoryvam/diffusion/sampling.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::policy {

namespace {
// c_noise = ln(σ)/4 spans about [−1.7, 1.1]; scaled so the sinusoidal features vary like DiT's 0..1000 steps.
constexpr double kNoiseEmbeddingScale = 250.0;

at::Tensor layer_norm_plain(const at::Tensor& x) { return torch::layer_norm(x, {x.size(-1)}); }

// Repeats every row of the encoded context n times (copies adjacent) and returns the actions repeated alike.
at::Tensor repeat_context(EncodedContext& ctx, const at::Tensor& actions, int64_t n) {
  if (n == 1) return actions;
  auto rep = [n](const at::Tensor& t) { return t.repeat_interleave(n, 0); };
  ctx.tokens = rep(ctx.tokens);
  ctx.mask = rep(ctx.mask);
  ctx.attn_mask = ctx.attn_mask.repeat_rows(n);
  for (auto& kv : ctx.kv) kv = {rep(kv.k), rep(kv.v)};
  return rep(actions);
}
}  // namespace

DiffusionActionHeadOptions DiffusionActionHeadOptions::from(const core::Config& cfg) {
  DiffusionActionHeadOptions o;
  auto i = [&](const char* k, int64_t d) { return cfg.get_or<int64_t>(std::string("action_head.") + k, d); };
  auto f = [&](const char* k, double d) { return cfg.get_or<double>(std::string("action_head.") + k, d); };
  o.action_dim(i("action_dim", o.action_dim()))
      .horizon(i("horizon", o.horizon()))
      .dim(i("dim", o.dim()))
      .num_enc_layers(i("num_enc_layers", o.num_enc_layers()))
      .num_dec_layers(i("num_dec_layers", o.num_dec_layers()))
      .num_heads(i("num_heads", o.num_heads()))
      .head_dim(i("head_dim", o.head_dim()))
      .ffn_mult(i("ffn_mult", o.ffn_mult()))
      .max_obs_tokens(i("max_obs_tokens", o.max_obs_tokens()))
      .max_mem_tokens(i("max_mem_tokens", o.max_mem_tokens()))
      .num_steps(i("num_steps", o.num_steps()))
      .sigma_data(f("sigma_data", o.sigma_data()))
      .sigma_min(f("sigma_min", o.sigma_min()))
      .sigma_max(f("sigma_max", o.sigma_max()))
      .sigma_scale(f("sigma_scale", o.sigma_scale()));
  return o;
}

void DiffusionActionHeadOptions::validate() const {
  if (obs_dim() <= 0 || mem_dim() <= 0 || lang_dim() <= 0 || proprio_dim() < 0)
    throw Error("action_head: obs_dim, mem_dim, lang_dim must be positive and proprio_dim >= 0");
  if (action_dim() <= 0 || horizon() <= 0 || dim() <= 0 || num_enc_layers() <= 0 || num_dec_layers() <= 0 ||
      num_heads() <= 0 || head_dim() <= 0 || ffn_mult() <= 0 || max_obs_tokens() <= 0 || max_mem_tokens() <= 0)
    throw Error("action_head: sizes (action_dim, horizon, dim, layers, heads, head_dim, ffn_mult) must be positive");
  if (dim() % 2) throw Error("action_head.dim must be even (sinusoidal noise embedding)");
  if (!(sigma_data() > 0 && sigma_min() > 0 && sigma_max() > sigma_min() && sigma_scale() > 0))
    throw Error("action_head: need sigma_data > 0, 0 < sigma_min < sigma_max, sigma_scale > 0");
  if (num_steps() < 1) throw Error("action_head.num_steps must be at least 1");
}

ContextEncoderLayerImpl::ContextEncoderLayerImpl(int64_t dim_, int64_t num_heads_, int64_t head_dim_,
                                                 int64_t ffn_mult_)
    : dim(dim_), num_heads(num_heads_), head_dim(head_dim_), ffn_mult(ffn_mult_) {
  reset();
}

void ContextEncoderLayerImpl::reset() {
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim})));
  attn = register_module("attn", nn::Attention(nn::AttentionOptions(dim, num_heads, head_dim).out_bias(true)));
  ffn = register_module("ffn", nn::FeedForward(nn::FeedForwardOptions(dim, ffn_mult).pre_norm(true)));
}

at::Tensor ContextEncoderLayerImpl::forward(const at::Tensor& x, const at::Tensor& mask) {
  at::Tensor h = x + attn->forward(norm(x), {}, mask);
  return h + ffn(h);
}

AdaLNDecoderLayerImpl::AdaLNDecoderLayerImpl(int64_t dim_, int64_t context_dim_, int64_t num_heads_,
                                             int64_t head_dim_, int64_t ffn_mult_)
    : dim(dim_), context_dim(context_dim_), num_heads(num_heads_), head_dim(head_dim_), ffn_mult(ffn_mult_) {
  reset();
}

void AdaLNDecoderLayerImpl::reset() {
  modulation = register_module("modulation", nn::AdaLNModulation(nn::AdaLNModulationOptions(dim, dim, 9)));
  self_attn = register_module("self_attn",
                              nn::Attention(nn::AttentionOptions(dim, num_heads, head_dim).out_bias(true)));
  cross = register_module(
      "cross", nn::Attention(nn::AttentionOptions(dim, num_heads, head_dim).context_dim(context_dim).out_bias(true)));
  ffn = register_module("ffn", nn::FeedForward(nn::FeedForwardOptions(dim, ffn_mult)));
}

at::Tensor AdaLNDecoderLayerImpl::forward(const at::Tensor& x, const at::Tensor& cond, const nn::KeyValue& context,
                                          const at::Tensor& mask) {
  check_shape(x, {-1, -1, dim}, "decoder layer input [B, H_a, D]");
  check_shape(cond, {x.size(0), dim}, "decoder layer condition [B, D]");
  return forward_modulated(x, modulate(cond), context, nn::AttentionMask::from(mask));
}

LayerModulation AdaLNDecoderLayerImpl::modulate(const at::Tensor& cond) {
  // Chunks: shift, scale, gate for self-attention, cross-attention, FFN.
  const std::vector<at::Tensor> m = modulation(cond);
  LayerModulation out;
  for (size_t k = 0; k < 3; ++k) {
    out.shift[k] = m[3 * k].unsqueeze(1);
    out.scale1[k] = 1 + m[3 * k + 1].unsqueeze(1);
    out.gate[k] = m[3 * k + 2].unsqueeze(1);
  }
  return out;
}

at::Tensor AdaLNDecoderLayerImpl::forward_modulated(const at::Tensor& x, const LayerModulation& m,
                                                    const nn::KeyValue& context, const nn::AttentionMask& mask) {
  check_shape(x, {-1, -1, dim}, "decoder layer input [B, H_a, D]");
  for (size_t k = 0; k < 3; ++k)
    for (const at::Tensor* t : {&m.shift[k], &m.scale1[k], &m.gate[k]})
      if (t->dim() != 3 || t->size(1) != 1 || t->size(2) != dim || (t->size(0) != x.size(0) && t->size(0) != 1))
        throw Error("decoder layer modulation: shape " + c10::str(t->sizes()) + ", expected [B, 1, D] or [1, 1, D], D = " +
                    std::to_string(dim));
  // adaLN: LayerNorm without affine parameters, then ·(1 + scale) + shift; the sub-block's output gated.
  auto normed = [&](const at::Tensor& h, size_t k) { return layer_norm_plain(h) * m.scale1[k] + m.shift[k]; };
  at::Tensor h = x + m.gate[0] * self_attn(normed(x, 0));
  h = h + m.gate[1] * cross->attend(normed(h, 1), context, mask);
  return h + m.gate[2] * ffn(normed(h, 2));
}

std::vector<LayerModulation> LayerModulation::split_rows(int64_t rows) const {
  std::vector<LayerModulation> out(static_cast<size_t>((shift[0].size(0) + rows - 1) / rows));
  for (size_t k = 0; k < 3; ++k) {
    const auto sh = shift[k].split(rows, 0), sc = scale1[k].split(rows, 0), g = gate[k].split(rows, 0);
    for (size_t i = 0; i < out.size(); ++i) {
      out[i].shift[k] = sh[i];
      out[i].scale1[k] = sc[i];
      out[i].gate[k] = g[i];
    }
  }
  return out;
}

std::vector<std::vector<LayerModulation>> split_modulation_rows(const std::vector<LayerModulation>& all,
                                                                int64_t rows) {
  std::vector<std::vector<LayerModulation>> blocks;
  for (const LayerModulation& layer : all) {
    const std::vector<LayerModulation> parts = layer.split_rows(rows);
    if (blocks.empty()) blocks.resize(parts.size());
    for (size_t i = 0; i < parts.size(); ++i) blocks[i].push_back(parts[i]);
  }
  return blocks;
}

DiffusionActionHeadImpl::DiffusionActionHeadImpl(const DiffusionActionHeadOptions& options_) : options(options_) {
  reset();
}

void DiffusionActionHeadImpl::reset() {
  options.validate();
  const int64_t d = options.dim();
  lang_proj = register_module("lang_proj", torch::nn::Linear(options.lang_dim(), d));
  if (options.proprio_dim() > 0)
    proprio_proj = register_module("proprio_proj", torch::nn::Linear(options.proprio_dim(), d));
  // Pathway 2 off: no memory projection exists, so G cannot influence the head.
  if (options.use_memory()) {
    mem_proj = register_module("mem_proj", torch::nn::Linear(options.mem_dim(), d));
    mem_pos = register_parameter("mem_pos", torch::randn({options.max_mem_tokens(), d}) * 0.02);
  }
  obs_proj = register_module("obs_proj", torch::nn::Linear(options.obs_dim(), d));
  type_embedding = register_parameter("type_embedding", torch::randn({4, d}) * 0.02);
  obs_pos = register_parameter("obs_pos", torch::randn({options.max_obs_tokens(), d}) * 0.02);
  action_pos = register_parameter("action_pos", torch::randn({options.horizon(), d}) * 0.02);
  encoder = register_module("encoder", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.num_enc_layers(); ++i)
    encoder->push_back(ContextEncoderLayer(d, options.num_heads(), options.head_dim(), options.ffn_mult()));
  encoder_norm = register_module("encoder_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  decoder = register_module("decoder", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.num_dec_layers(); ++i)
    decoder->push_back(AdaLNDecoderLayer(d, d, options.num_heads(), options.head_dim(), options.ffn_mult()));
  noise_embedding = register_module("noise_embedding", nn::TimestepEmbedding(nn::TimestepEmbeddingOptions(d, d)));
  action_in = register_module("action_in", torch::nn::Linear(options.action_dim(), d));
  out_norm = register_module("out_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  action_out = register_module("action_out", torch::nn::Linear(d, options.action_dim()));
}

EncodedContext DiffusionActionHeadImpl::encode(const ActionCondition& cond) {
  check_shape(cond.language, {-1, options.lang_dim()}, "action head language [B, d_lang]");
  const int64_t B = cond.language.size(0), d = options.dim();
  const auto bool_opts = torch::TensorOptions().dtype(torch::kBool).device(cond.language.device());
  std::vector<at::Tensor> tokens, masks;
  // Language token.
  tokens.push_back((nn::linear(lang_proj, cond.language) + type_embedding[0]).unsqueeze(1));
  masks.push_back(torch::ones({B, 1}, bool_opts));
  // Proprio token.
  if (options.proprio_dim() > 0) {
    check_shape(cond.proprio, {B, options.proprio_dim()}, "action head proprio [B, D_prop]");
    tokens.push_back((nn::linear(proprio_proj, cond.proprio) + type_embedding[1]).unsqueeze(1));
    masks.push_back(torch::ones({B, 1}, bool_opts));
  }
  // Pathway 2: memory tokens G first, then the observation tokens (Z_obs = [G ; Z_den]).
  if (options.use_memory()) {
    check_shape(cond.memory, {B, -1, options.mem_dim()}, "action head memory G [B, K, d]");
    const int64_t K = cond.memory.size(1);
    if (K > options.max_mem_tokens())
      throw Error("action head: K = " + std::to_string(K) + " memory tokens exceed action_head.max_mem_tokens = " +
                  std::to_string(options.max_mem_tokens()));
    tokens.push_back(nn::linear(mem_proj, cond.memory) + type_embedding[2] + mem_pos.slice(0, 0, K));
    if (cond.memory_mask.defined()) {
      check_shape(cond.memory_mask, {B, K}, "action head memory mask [B, K]");
      masks.push_back(cond.memory_mask.to(torch::kBool));
    } else {
      masks.push_back(torch::ones({B, K}, bool_opts));
    }
  }
  check_shape(cond.obs, {B, -1, options.obs_dim()}, "action head observation tokens Z_den [B, N_den, D_obs]");
  const int64_t N = cond.obs.size(1);
  if (N > options.max_obs_tokens())
    throw Error("action head: N_den = " + std::to_string(N) + " exceeds action_head.max_obs_tokens = " +
                std::to_string(options.max_obs_tokens()));
  tokens.push_back(nn::linear(obs_proj, cond.obs) + type_embedding[3] + obs_pos.slice(0, 0, N));
  masks.push_back(torch::ones({B, N}, bool_opts));

  EncodedContext ctx;
  ctx.tokens = torch::cat(tokens, 1);
  ctx.mask = torch::cat(masks, 1);
  ctx.attn_mask = nn::AttentionMask::from(ctx.mask);
  for (const auto& layer : *encoder) ctx.tokens = layer->as<ContextEncoderLayer>()->forward(ctx.tokens, ctx.mask);
  ctx.tokens = encoder_norm(ctx.tokens);
  (void)d;
  for (const auto& layer : *decoder) ctx.kv.push_back(layer->as<AdaLNDecoderLayer>()->cross->project_kv(ctx.tokens));
  return ctx;
}

at::Tensor DiffusionActionHeadImpl::network(const at::Tensor& x_in, const at::Tensor& c_noise,
                                            const EncodedContext& ctx) {
  check_shape(c_noise, {x_in.size(0)}, "action head c_noise [B]");
  return network_modulated(x_in, modulations(c_noise), ctx);
}

std::vector<LayerModulation> DiffusionActionHeadImpl::modulations(const at::Tensor& c_noise) {
  check_dim(c_noise, 1, "action head c_noise [n]");
  const at::Tensor cond = noise_embedding(c_noise * kNoiseEmbeddingScale);  // [n, D]
  std::vector<LayerModulation> m;
  for (const auto& layer : *decoder) m.push_back(layer->as<AdaLNDecoderLayer>()->modulate(cond));
  return m;
}

at::Tensor DiffusionActionHeadImpl::network_modulated(const at::Tensor& x_in, const std::vector<LayerModulation>& m,
                                                      const EncodedContext& ctx) {
  check_shape(x_in, {-1, options.horizon(), options.action_dim()}, "action head input [B, H_a, d_a]");
  if (ctx.kv.size() != decoder->size() || m.size() != decoder->size())
    throw Error("action head: context or modulations were not produced by encode() / modulations()");
  at::Tensor h = nn::linear(action_in, x_in) + action_pos;
  for (size_t i = 0; i < decoder->size(); ++i)
    h = decoder[i]->as<AdaLNDecoderLayer>()->forward_modulated(h, m[i], ctx.kv[i], ctx.attn_mask);
  return nn::linear(action_out, out_norm(h));
}

at::Tensor DiffusionActionHeadImpl::denoise(const at::Tensor& x, const at::Tensor& sigma, const EncodedContext& ctx) {
  check_shape(sigma, {x.size(0)}, "action head sigma [B]");
  const diffusion::EdmPreconditioning pre(options.sigma_data());
  const at::Tensor s = sigma.to(x.dtype());
  const auto c = pre.coefficients(s);
  return pre.combine(x, network_modulated(diffusion::expand_like(c.in, x) * x, modulations(c.noise), ctx), s);
}

ActionLoss DiffusionActionHeadImpl::loss(const at::Tensor& clean, const ActionCondition& cond,
                                         c10::optional<at::Generator> generator, int64_t noise_samples) {
  check_shape(clean, {-1, options.horizon(), options.action_dim()}, "action head target actions [B, H_a, d_a]");
  if (noise_samples < 1) throw Error("action head: noise_samples must be >= 1");
  EncodedContext ctx = encode(cond);
  const at::Tensor actions = repeat_context(ctx, clean, noise_samples);
  const int64_t B = actions.size(0);
  const at::Tensor sigma = diffusion::sample_log_logistic_sigma(B, std::log(options.sigma_data()),
                                                                options.sigma_scale(), options.sigma_min(),
                                                                options.sigma_max(), generator)
                               .to(actions.device());
  const at::Tensor noise =
      core::shard_randn(actions.sizes(), generator, torch::dtype(torch::kFloat)).to(actions.device());
  auto col = [](const at::Tensor& t) { return t.view({-1, 1, 1}); };
  const at::Tensor noisy = actions + noise * col(sigma);
  // k-diffusion's EDM loss: the network regresses the target that makes D(noisy; σ) equal the clean actions.
  const auto c = diffusion::EdmPreconditioning(options.sigma_data()).coefficients(sigma);
  const at::Tensor out = network(col(c.in) * noisy, c.noise, ctx);
  const at::Tensor target = (actions - col(c.skip) * noisy) / col(c.out);
  return {torch::mse_loss(out, target), sigma};
}

at::Tensor DiffusionActionHeadImpl::sample_from(const ActionCondition& cond, const at::Tensor& noise) {
  check_shape(noise, {cond.language.size(0), options.horizon(), options.action_dim()},
              "action head initial noise [B, H_a, d_a]");
  EncodedContext ctx = encode(cond);
  ctx.attn_mask = ctx.attn_mask.reused();  // every step and layer reads it
  const at::Tensor sigmas = diffusion::exponential_sigmas(options.num_steps(), options.sigma_min(), options.sigma_max());
  const auto s = sigmas.accessor<float, 1>();
  at::Tensor x = noise.to(cond.language.device()) * s[0];
  // Every row shares σ at a step, so the preconditioning of all steps is one pass over the σs, read back as
  // numbers (x·c_in then costs one operator), and the noise conditioning of all steps is one batched pass ([steps,
  // 1, D] per modulation tensor) instead of an embedding and a modulation GEMM per step and layer; step i reads
  // block i. The preconditioning is denoise()'s bit for bit; the batched modulations equal per-step ones up to a
  // GEMM's rounding over fewer rows (tested).
  const int64_t steps = sigmas.size(0) - 1;
  const auto c = diffusion::EdmPreconditioning(options.sigma_data()).coefficients(sigmas.narrow(0, 0, steps));
  const auto c_in = c.in.accessor<float, 1>(), c_skip = c.skip.accessor<float, 1>(), c_out = c.out.accessor<float, 1>();
  const auto per_step = split_modulation_rows(modulations(c.noise.to(x.device())), 1);
  for (int64_t i = 0; i < steps; ++i) {
    const at::Tensor denoised = x * c_skip[i] + network_modulated(x * c_in[i], per_step[i], ctx) * c_out[i];
    x = diffusion::ddim_step(x, denoised, s[i], s[i + 1]);
  }
  return x;
}

at::Tensor DiffusionActionHeadImpl::sample(const ActionCondition& cond, uint64_t seed) {
  at::Generator gen = at::detail::createCPUGenerator(seed);
  const at::Tensor noise =
      at::randn({cond.language.size(0), options.horizon(), options.action_dim()}, gen, torch::dtype(torch::kFloat));
  return sample_from(cond, noise);
}

}  // namespace mvam::policy
