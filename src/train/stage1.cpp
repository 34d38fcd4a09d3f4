#include "memoryvam/train/stage1.h"

#include <ATen/record_function.h>

#include <algorithm>
#include <chrono>
#include <filesystem>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/backbone/decoupled_cross_attention.h"
#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/memory/history_cache.h"
#include "memoryvam/nn/attention.h"
#include "memoryvam/core/op_census.h"
#include "memoryvam/train/loop_options.h"
#include "memoryvam/train/shard_windows.h"
#include "memoryvam/train/step_profile.h"

namespace mvam::train {

namespace fs = std::filesystem;

Stage1Trainable parse_stage1_trainable(const std::string& name) {
  if (name == "all") return Stage1Trainable::kAll;
  if (name == "attention") return Stage1Trainable::kAttention;
  throw Error("stage1.trainable = '" + name + "': use \"all\" or \"attention\"");
}

Stage1Options Stage1Options::from(const core::Config& cfg) {
  Stage1Options o;
  read_loop_options(cfg, "stage1.", o);
  o.memoryless_steps = cfg.get_or<int64_t>("stage1.memoryless_steps", o.memoryless_steps);
  o.memory_lr_mult = cfg.get_or<double>("stage1.memory_lr_mult", o.memory_lr_mult);
  o.trainable = parse_stage1_trainable(cfg.get_or<std::string>("stage1.trainable", "all"));
  o.lambda_recon = cfg.get_or<double>("recon.lambda", o.lambda_recon);
  read_memory_loss_options(cfg, o);
  o.optimizer = OptimizerOptions::from(cfg, "stage1");
  o.validate();
  return o;
}

void Stage1Options::validate() const {
  if (memoryless_steps < 0) throw Error("stage1.memoryless_steps must be >= 0");
  if (memory_lr_mult <= 0) throw Error("stage1.memory_lr_mult must be > 0");
  if (lambda_recon < 0) throw Error("recon.lambda must be >= 0");
  validate_memory_loss_options(*this);
  optimizer.validate();
}

Stage1ModelImpl::Stage1ModelImpl(const core::Config& cfg) {
  memory_config = memory::MemoryConfig::from(cfg);
  text_encoder = backbone::make_text_encoder(cfg);
  autoencoder = register_module("autoencoder", backbone::ImageAutoencoder(backbone::ImageAutoencoderOptions::from(cfg)));
  backbone = backbone::make_video_backbone(cfg, memory_config.in_backbone());
  register_module("backbone", backbone->module());
  // Memory modules exist whenever some pathway uses G; Stage 1 trains them through recon + eos (and the video
  // loss when Pathway 1 is on).
  if (memory_config.enabled()) {
    recap = register_module("recap", memory::RecapCompressor(memory_config.recap));
    recon = register_module("recon", memory::ReconDecoder(memory_config.recon));
    if (memory_config.recon.ahead() > 0) ahead = register_module("ahead", memory::ReconDecoder(memory_config.recon));
    memory::CueGateOptions go = memory_config.gate;
    const int64_t pooled = backbone->feature_dims().pooled_dim;
    const std::string kind = backbone->kind();
    if (go.d_vis() != pooled)
      throw Error("cue_gate.d_vis = " + std::to_string(go.d_vis()) + " but the backbone's pooled features are " +
                  std::to_string(pooled) + " wide; set cue_gate.d_vis (or memory." + kind +
                  ".d_vis where the preset has that table) = " + std::to_string(pooled));
    if (go.d_lang() != text_encoder->pooled_dim())
      throw Error("cue_gate.d_lang = " + std::to_string(go.d_lang()) + " but text_encoder.pooled_dim = " +
                  std::to_string(text_encoder->pooled_dim()) + "; make them equal");
    cue_gate = register_module("cue_gate", memory::CueGate(go));
  }
}

GroupRules Stage1ModelImpl::group_rules(double memory_lr_mult, Stage1Trainable trainable) const {
  GroupRules r;
  r.memory_lr_mult = memory_lr_mult;
  r.frozen_prefixes = {"autoencoder."};
  r.memory_prefixes = {"recap.", "recon.", "ahead.", "cue_gate."};
  for (const auto& n : backbone->memory_parameter_names()) r.memory_prefixes.push_back("backbone." + n);
  if (trainable == Stage1Trainable::kAttention) r.base_names = attention_parameter_names();
  return r;
}

std::vector<std::string> Stage1ModelImpl::attention_parameter_names() const {
  // Attention is found by module type, not by name: the UNet's "mid_attn" is a whole transformer block.
  const auto memory = backbone->memory_parameter_names();
  std::vector<std::string> names;
  for (const auto& item : backbone->module()->named_modules("backbone")) {
    const torch::nn::Module& m = *item.value();
    if (!m.as<nn::AttentionImpl>() && !m.as<mvam::backbone::DecoupledCrossAttentionImpl>()) continue;
    for (const auto& p : m.named_parameters(/*recurse=*/true)) {
      const std::string full = item.key() + "." + p.key();
      if (std::find(memory.begin(), memory.end(), full.substr(std::string("backbone.").size())) == memory.end())
        names.push_back(full);
    }
  }
  return names;
}

Stage1Loss stage1_loss(Stage1ModelImpl& model, const WindowBatch& batch, const backbone::TextEncoding& text,
                       const Stage1Options& options, uint64_t seed) {
  Stage1Loss out;
  backbone::VideoConditioning cond{text.tokens, text.mask, {}, {}};
  memory::RecapOutput G;
  const memory::MemoryConfig& mc = model.memory_config;
  // Memory: G from the noised history (σ_clip), fed to Pathway 1 when the variant has it.
  if (mc.enabled()) {
    RECORD_USER_SCOPE(kScopeMemory);
    G = model.recap(model.recap->add_noise(batch.history, options.sigma_clip));
    if (mc.in_backbone()) {
      cond.memory = G.tokens;
      cond.memory_mask = G.mask;
    }
  }
  // L_video: the backbone's own denoising / velocity loss on the future latents.
  backbone::VideoLoss vl;
  {
    RECORD_USER_SCOPE(kScopeBackbone);
    vl = model.backbone->loss(batch.context, batch.future, cond);
  }
  out.video = vl.loss;
  out.video_mse = vl.mse.detach();
  out.loss = vl.loss;
  if (!mc.enabled()) return out;
  // L_recon: G must explain each step's change x_j - x_{j-1} of the (clean) history, in the units the recap reads.
  {
    RECORD_USER_SCOPE(kScopeMemory);
    const at::Tensor x = model.recap->standardize(batch.history.embeddings);
    memory::ReconTargets rt = memory::recon_targets(x, batch.history.mask, batch.history.frame_index);
    out.recon = memory::recon_loss(model.recon(G.tokens, rt.x_prev, G.mask), rt.delta, rt.mask);
    // L_ahead: G must also foresee the change K frames past the history, x_{t+K} − x_t, in the same units.
    if (model.ahead) {
      if (!batch.ahead_from.defined()) throw Error("stage1: recon.ahead is on but the batch has no look-ahead frames");
      out.ahead = memory::ahead_loss(*model.ahead, G, model.recap->standardize(batch.ahead_from),
                                     model.recap->standardize(batch.ahead_to));
    }
  }
  // L_eos: the Cue Gate on pooled features of one fixed-noise forward (detached by the gate) plus G and ℓ.
  at::Tensor pooled;
  {
    RECORD_USER_SCOPE(kScopeBackbone);
    torch::NoGradGuard no_grad;
    // The noise is a batch-row draw (core/batch_shard.h), as backbone->features(..., seed) would make it alone.
    const backbone::VideoShape s = model.backbone->video_shape();
    auto gen = at::detail::createCPUGenerator(seed);
    const at::Tensor eps = core::shard_randn({batch.context.size(0), s.future_frames, s.channels, s.height, s.width},
                                             gen, torch::kFloat)
                               .to(batch.context.device());
    pooled = model.backbone->features_from_noise(batch.context, cond, eps, std::nullopt).pooled;
  }
  RECORD_USER_SCOPE(kScopeMemory);
  memory::CueGateOutput q = model.cue_gate(pooled, G.tokens, text.pooled, G.mask);
  out.eos = memory::cue_gate_loss(q.logits, batch.complete, mc.gate.m_eos());
  out.loss = out.loss + options.lambda_recon * out.recon + options.lambda_eos * out.eos;
  if (out.ahead.defined()) out.loss = out.loss + mc.recon.ahead_lambda() * out.ahead;
  return out;
}

data::WindowOptions window_options(const Stage1ModelImpl& model, int64_t frame_stride, uint64_t seed) {
  const backbone::VideoShape vs = model.backbone->video_shape();
  return data::WindowOptions()
      .context(vs.context_frames)
      .horizon(vs.future_frames)
      .stride(frame_stride)
      .w_eos(model.memory_config.gate.w_eos())
      .seed(seed)
      .history_stretch_max(model.memory_config.history.time_stretch_max());
}

Stage1Task::Stage1Task(Stage1Model model, const TrainingData& data, Stage1Options options, uint64_t seed)
    : model_(std::move(model)),
      data_(data),
      options_(std::move(options)),
      sampler_(data.lengths(), window_options(*model_, options_.frame_stride, seed)),
      seed_(seed) {
  // The run's device is the model's: the instructions' encodings go there once, each batch every step.
  device_ = model_->parameters().front().device();
  text_ = model_->text_encoder->encode(data.instructions()).to(device_);
  model_->autoencoder->eval();
}

std::vector<ParamGroup> Stage1Task::param_groups() {
  return group_parameters(*model_, model_->group_rules(options_.memory_lr_mult, options_.trainable));
}

StepOutput Stage1Task::compute_loss(int64_t step) {
  WindowBatch b;
  {
    RECORD_USER_SCOPE(kScopeData);
    auto windows = shard_windows(sampler_, step, options_.batch_size);
    b = data_.batch(windows, model_->memory_config.history, /*action_horizon=*/0, model_->memory_config.gate.w_eos(),
                    model_->ahead ? model_->memory_config.recon.ahead() : 0)
            .to(device_);
  }
  model_->autoencoder->eval();
  Stage1Loss l = stage1_loss(*model_, b, text_.index_select(b.instruction_ids), options_,
                             core::derive_seed(seed_, "stage1/features/" + std::to_string(step)));
  StepOutput out;
  out.loss = l.loss;
  out.samples = options_.batch_size;
  out.metrics["video"] = l.video.item<double>();
  out.metrics["video_mse"] = l.video_mse.item<double>();
  if (l.recon.defined()) out.metrics["recon"] = l.recon.item<double>();
  if (l.ahead.defined()) out.metrics["ahead"] = l.ahead.item<double>();
  if (l.eos.defined()) out.metrics["eos"] = l.eos.item<double>();
  return out;
}

StepFlops Stage1Task::count_step_flops(int64_t step) {
  auto windows = sampler_.sample(step, options_.batch_size);
  WindowBatch b = data_.batch(windows, model_->memory_config.history, 0, model_->memory_config.gate.w_eos(),
                              model_->ahead ? model_->memory_config.recon.ahead() : 0)
                      .to(device_);
  auto text = text_.index_select(b.instruction_ids);
  StepFlops f;
  f.forward = core::count_flops([&] { stage1_loss(*model_, b, text, options_, 0); });
  if (model_->memory_config.enabled()) {
    backbone::VideoConditioning cond{text.tokens, text.mask, {}, {}};
    if (model_->memory_config.in_backbone()) {
      torch::NoGradGuard no_grad;
      memory::RecapOutput G = model_->recap(b.history);
      cond.memory = G.tokens;
      cond.memory_mask = G.mask;
    }
    torch::NoGradGuard no_grad;
    f.feature_pass = core::count_flops([&] { model_->backbone->features(b.context, cond, std::nullopt, 0); });
  }
  f.step = 3.0 * (f.forward - f.feature_pass) + f.feature_pass;
  return f;
}

std::string Stage1Task::state_json() const {
  // The sampler is a pure function of (seed, step): its position is the checkpoint's step.
  return nlohmann::json{{"sampler", "window"}, {"seed", seed_}, {"frames", sampler_.num_frames()}}.dump();
}

Stage1Result run_stage1(const core::Config& cfg, const std::vector<std::string>& files,
                        const std::string& autoencoder_path, const std::string& out_dir, const RunBudget& budget) {
  // Data: latents via the trained, frozen autoencoder; history embeddings from the caches.
  const bool embeddings = memory::MemoryConfig::from(cfg).enabled();
  return run_stage1(cfg, load_training_data(cfg, files, autoencoder_path, embeddings), autoencoder_path, out_dir,
                    budget);
}

Stage1Result run_stage1(const core::Config& cfg_in, const TrainingData& data, const std::string& autoencoder_path,
                        const std::string& out_dir, const RunBudget& budget) {
  core::Config cfg = cfg_in;
  Stage1Options opts = Stage1Options::from(cfg);
  if (budget.max_steps > 0) opts.max_steps = budget.max_steps;
  const c10::Device device = core::device_from_config(cfg);  // a GPU that is not there fails here, by name
  core::precision_from_config(cfg);
  const uint64_t seed = static_cast<uint64_t>(cfg.get_or<int64_t>("run.seed", 0));
  const auto t0 = std::chrono::steady_clock::now();
  auto minutes_left = [&] {
    if (budget.minutes <= 0) return 0.0;
    const double used = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / 60.0;
    return std::max(1e-3, budget.minutes - used);
  };
  const bool with_memory = memory::MemoryConfig::from(cfg).enabled();
  require_training_data(data, with_memory, "stage1");
  core::Config none_cfg = cfg;
  none_cfg.set("run.variant=\"none\"");
  Stage1Result result;

  // Phase 1: memoryless.
  const std::string dir1 = (fs::path(out_dir) / "memoryless").string();
  const std::string dir2 = (fs::path(out_dir) / "memory").string();
  const bool phase2_started = latest_checkpoint(dir2).has_value();
  if (opts.memoryless_steps > 0 || !with_memory) {
    const int64_t steps1 = with_memory ? opts.memoryless_steps : opts.max_steps;
    auto done1 = latest_checkpoint(dir1);
    if (!phase2_started && (!done1 || core::read_checkpoint_info(*done1).step < steps1)) {
      core::seed_everything(seed);
      Stage1Model m1(none_cfg);
      core::load_module(*m1->autoencoder, autoencoder_path);
      m1->to(device);
      Stage1Task task(m1, data, opts, seed);
      result.memoryless = run_training(task, trainer_options(opts, dir1, steps1, minutes_left(), "stage1 memoryless", budget.group), none_cfg);
      if (budget.count_flops) result.memoryless_flops = task.count_step_flops(0);
      if (!result.memoryless.reached_max_steps) {
        result.memoryless_checkpoint = result.final_checkpoint = result.memoryless.last_checkpoint;
        return result;  // budget spent: the next invocation resumes phase 1
      }
    }
    result.memoryless_checkpoint = latest_checkpoint(dir1).value_or("");
    if (!with_memory) {
      result.final_checkpoint = result.memoryless_checkpoint;
      return result;
    }
  }

  // Phase 2: the memory model, warm-started from phase 1 unless it already has checkpoints of its own.
  core::seed_everything(core::derive_seed(seed, "stage1/memory"));
  Stage1Model m2(cfg);
  core::load_module(*m2->autoencoder, autoencoder_path);
  if (!phase2_started && !result.memoryless_checkpoint.empty()) {
    WarmStartReport ws = warm_start(*m2, result.memoryless_checkpoint);
    m2->backbone->init_memory_from_text();
    spdlog::info("stage1: warm start from {}: {} tensors loaded, {} new (memory) tensors initialised",
                 result.memoryless_checkpoint, ws.loaded.size(), ws.initialised.size());
  }
  // The recap's input statistics come from this data (a resumed run reloads the same ones from its checkpoint).
  set_recap_input_stats(*m2->recap, data);
  m2->to(device);
  Stage1Task task(m2, data, opts, core::derive_seed(seed, "stage1/memory"));
  result.memory = run_training(task, trainer_options(opts, dir2, opts.max_steps, minutes_left(), "stage1 memory", budget.group), cfg);
  if (budget.count_flops) result.memory_flops = task.count_step_flops(0);
  result.final_checkpoint = result.memory.last_checkpoint;
  return result;
}

}  // namespace mvam::train
