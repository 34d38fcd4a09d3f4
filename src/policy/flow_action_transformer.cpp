#include "memoryvam/policy/flow_action_transformer.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/diffusion/rectified_flow.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::policy {

namespace {
// Flow time t ∈ [0, 1] is embedded like DiT's diffusion steps 0..1000.
constexpr double kTimeEmbeddingScale = 1000.0;
}  // namespace

FlowActionTransformerOptions FlowActionTransformerOptions::from(const core::Config& cfg) {
  FlowActionTransformerOptions o;
  auto i = [&](const char* k, int64_t d) { return cfg.get_or<int64_t>(std::string("action_transformer.") + k, d); };
  o.action_dim(i("action_dim", o.action_dim()))
      .horizon(i("horizon", o.horizon()))
      .dim(i("dim", o.dim()))
      .num_layers(i("num_layers", o.num_layers()))
      .num_heads(i("num_heads", o.num_heads()))
      .head_dim(i("head_dim", o.head_dim()))
      .ffn_mult(i("ffn_mult", o.ffn_mult()))
      .num_steps(i("num_steps", o.num_steps()))
      .time_sampling(cfg.get_or<std::string>("action_transformer.time_sampling", o.time_sampling()));
  return o;
}

void FlowActionTransformerOptions::validate() const {
  if (vis_dim() <= 0 || mem_dim() <= 0 || lang_dim() <= 0 || proprio_dim() < 0)
    throw Error("action_transformer: vis_dim, mem_dim, lang_dim must be positive and proprio_dim >= 0");
  if (action_dim() <= 0 || horizon() <= 0 || dim() <= 0 || num_layers() <= 0 || num_heads() <= 0 ||
      head_dim() <= 0 || ffn_mult() <= 0 || num_steps() <= 0)
    throw Error("action_transformer: sizes (action_dim, horizon, dim, num_layers, heads, head_dim, ffn_mult, "
                "num_steps) must be positive");
  if (dim() % 2) throw Error("action_transformer.dim must be even (sinusoidal time embedding)");
  if (time_sampling() != "uniform" && time_sampling() != "logit_normal")
    throw Error("action_transformer.time_sampling must be \"uniform\" or \"logit_normal\", got \"" +
                time_sampling() + "\"");
}

FlowActionTransformerImpl::FlowActionTransformerImpl(const FlowActionTransformerOptions& options_)
    : options(options_) {
  reset();
}

void FlowActionTransformerImpl::reset() {
  options.validate();
  const int64_t d = options.dim();
  lang_proj = register_module("lang_proj", torch::nn::Linear(options.lang_dim(), d));
  if (options.proprio_dim() > 0)
    proprio_proj = register_module("proprio_proj", torch::nn::Linear(options.proprio_dim(), d));
  action_in = register_module("action_in", torch::nn::Linear(options.action_dim(), d));
  action_pos = register_parameter("action_pos", torch::randn({options.horizon(), d}) * 0.02);
  time_embedding = register_module("time_embedding", nn::TimestepEmbedding(nn::TimestepEmbeddingOptions(d, d)));
  layers = register_module("layers", torch::nn::ModuleList());
  // ρ_n maps G into layer n's visual token width (Pathway 2 only; without it G has no path into the decoder).
  if (options.use_memory()) memory_proj = register_module("memory_proj", torch::nn::ModuleList());
  for (int64_t n = 0; n < options.num_layers(); ++n) {
    layers->push_back(AdaLNDecoderLayer(d, options.vis_dim(), options.num_heads(), options.head_dim(),
                                        options.ffn_mult()));
    if (options.use_memory()) memory_proj->push_back(torch::nn::Linear(options.mem_dim(), options.vis_dim()));
  }
  out_norm = register_module("out_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  action_out = register_module("action_out", torch::nn::Linear(d, options.action_dim()));
}

FlowActionTransformerImpl::LayerContexts FlowActionTransformerImpl::prepare(const FlowCondition& cond) {
  check_shape(cond.language, {-1, options.lang_dim()}, "flow action transformer language [B, d_lang]");
  const int64_t B = cond.language.size(0);
  const int64_t Lb = static_cast<int64_t>(cond.layer_tokens.size());
  if (Lb == 0) throw Error("flow action transformer: no backbone layer tokens given (FlowCondition::layer_tokens)");
  if (!cond.layer_masks.empty() && static_cast<int64_t>(cond.layer_masks.size()) != Lb)
    throw Error("flow action transformer: layer_masks must be empty or one per layer token tensor");
  const auto bool_opts = torch::TensorOptions().dtype(torch::kBool).device(cond.language.device());
  at::Tensor mem_mask;
  if (options.use_memory()) {
    check_shape(cond.memory, {B, -1, options.mem_dim()}, "flow action transformer memory G [B, K, d]");
    mem_mask = cond.memory_mask.defined() ? cond.memory_mask.to(torch::kBool)
                                          : torch::ones({B, cond.memory.size(1)}, bool_opts);
    check_shape(mem_mask, {B, cond.memory.size(1)}, "flow action transformer memory mask [B, K]");
  }
  LayerContexts ctx;
  for (int64_t n = 0; n < options.num_layers(); ++n) {
    // Decoder layer n reads backbone layer ⌊n·L_b / L⌋.
    const int64_t l = n * Lb / options.num_layers();
    at::Tensor c = cond.layer_tokens[l];
    check_shape(c, {B, -1, options.vis_dim()}, "flow action transformer C_vis^(" + std::to_string(l) + ") [B, N, D_vis]");
    at::Tensor m = cond.layer_masks.empty() ? torch::ones({B, c.size(1)}, bool_opts)
                                            : cond.layer_masks[l].to(torch::kBool);
    // C_act^(n) = [C_vis^(n) ; ρ_n(G)].
    if (options.use_memory()) {
      c = torch::cat({c, memory_proj[n]->as<torch::nn::Linear>()->forward(cond.memory)}, 1);
      m = torch::cat({m, mem_mask}, 1);
    }
    ctx.kv.push_back(layers[n]->as<AdaLNDecoderLayer>()->cross->project_kv(c));
    ctx.mask.push_back(nn::AttentionMask::from(m));
  }
  ctx.static_cond = nn::linear(lang_proj, cond.language);
  if (options.proprio_dim() > 0) {
    check_shape(cond.proprio, {B, options.proprio_dim()}, "flow action transformer proprio [B, D_prop]");
    ctx.static_cond = ctx.static_cond + nn::linear(proprio_proj, cond.proprio);
  }
  return ctx;
}

at::Tensor FlowActionTransformerImpl::velocity(const at::Tensor& x_t, const at::Tensor& t, const LayerContexts& ctx) {
  check_shape(x_t, {-1, options.horizon(), options.action_dim()}, "flow action transformer x_t [B, H_a, d_a]");
  check_shape(t, {x_t.size(0)}, "flow action transformer t [B]");
  const at::Tensor cond = time_embedding(t * kTimeEmbeddingScale) + ctx.static_cond;
  std::vector<LayerModulation> m;
  for (int64_t n = 0; n < options.num_layers(); ++n) m.push_back(layers[n]->as<AdaLNDecoderLayer>()->modulate(cond));
  return velocity_modulated(x_t, m, ctx);
}

at::Tensor FlowActionTransformerImpl::velocity_modulated(const at::Tensor& x_t,
                                                         const std::vector<LayerModulation>& m,
                                                         const LayerContexts& ctx) {
  check_shape(x_t, {-1, options.horizon(), options.action_dim()}, "flow action transformer x_t [B, H_a, d_a]");
  if (static_cast<int64_t>(m.size()) != options.num_layers())
    throw Error("flow action transformer: expected modulations for " + std::to_string(options.num_layers()) +
                " layers");
  at::Tensor h = nn::linear(action_in, x_t) + action_pos;
  for (int64_t n = 0; n < options.num_layers(); ++n)
    h = layers[n]->as<AdaLNDecoderLayer>()->forward_modulated(h, m[n], ctx.kv[n], ctx.mask[n]);
  return nn::linear(action_out, out_norm(h));
}

ActionLoss FlowActionTransformerImpl::loss(const at::Tensor& clean, const FlowCondition& cond,
                                           c10::optional<at::Generator> generator, int64_t noise_samples) {
  check_shape(clean, {-1, options.horizon(), options.action_dim()}, "flow target actions [B, H_a, d_a]");
  if (noise_samples < 1) throw Error("flow action transformer: noise_samples must be >= 1");
  LayerContexts ctx = prepare(cond);
  // noise_samples noise draws per chunk share its prepared context (copies adjacent).
  auto rep = [noise_samples](const at::Tensor& x) {
    return noise_samples == 1 ? x : x.repeat_interleave(noise_samples, 0);
  };
  for (auto& kv : ctx.kv) kv = {rep(kv.k), rep(kv.v)};
  for (auto& m : ctx.mask) m = m.repeat_rows(noise_samples);
  ctx.static_cond = rep(ctx.static_cond);
  const at::Tensor actions = rep(clean);
  const int64_t B = actions.size(0);
  diffusion::FlowOptions fo;
  fo.time_sampling = options.time_sampling();
  const at::Tensor t = diffusion::sample_flow_time(B, fo, generator).to(actions.device());
  const at::Tensor noise =
      core::shard_randn(actions.sizes(), generator, torch::dtype(torch::kFloat)).to(actions.device());
  const at::Tensor v = velocity(diffusion::flow_interpolate(actions, noise, t), t, ctx);
  return {torch::mse_loss(v, diffusion::flow_velocity_target(actions, noise)), t};
}

at::Tensor FlowActionTransformerImpl::sample_from(const FlowCondition& cond, const at::Tensor& noise) {
  check_shape(noise, {cond.language.size(0), options.horizon(), options.action_dim()},
              "flow initial noise [B, H_a, d_a]");
  LayerContexts ctx = prepare(cond);
  for (auto& m : ctx.mask) m = m.reused();  // every step reads them
  // The Euler steps' times are fixed, so every step's conditioning (time embedding + the row's static part) and
  // adaLN modulation come from one batched pass, [steps·B, D], instead of a pass per step; step i reads rows
  // i·B .. i·B + B − 1. sample_flow_euler calls the field once per step, in order, at t = 1 − i/N.
  const int64_t N = options.num_steps(), B = noise.size(0);
  const at::Tensor times =  // [N], computed in double and rounded once, as the sampler's own t
      (1.0 - torch::arange(N, torch::kDouble) / static_cast<double>(N)).to(ctx.static_cond.options());
  const at::Tensor cond_all = (time_embedding(times * kTimeEmbeddingScale).unsqueeze(1) + ctx.static_cond.unsqueeze(0))
                                  .reshape({N * B, -1});
  std::vector<LayerModulation> all;
  for (int64_t n = 0; n < options.num_layers(); ++n) all.push_back(layers[n]->as<AdaLNDecoderLayer>()->modulate(cond_all));
  const auto per_step = split_modulation_rows(all, B);
  int64_t step = 0;
  return diffusion::sample_flow_euler(
      [&](const at::Tensor& x, const at::Tensor&) {
        if (step >= N) throw Error("flow action transformer: the sampler took more than num_steps steps");
        return velocity_modulated(x, per_step[step++], ctx);
      },
      noise.to(cond.language.device()), N);
}

at::Tensor FlowActionTransformerImpl::sample(const FlowCondition& cond, uint64_t seed) {
  at::Generator gen = at::detail::createCPUGenerator(seed);
  const at::Tensor noise =
      at::randn({cond.language.size(0), options.horizon(), options.action_dim()}, gen, torch::dtype(torch::kFloat));
  return sample_from(cond, noise);
}

}  // namespace mvam::policy
