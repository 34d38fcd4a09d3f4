#include "memoryvam/train/stage2.h"

#include <ATen/record_function.h>

#include <algorithm>
#include <array>
#include <filesystem>
#include <optional>
#include <unordered_set>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/memory/history_cache.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/policy/processor.h"
#include "memoryvam/train/loop_options.h"
#include "memoryvam/train/shard_windows.h"
#include "memoryvam/train/step_profile.h"

namespace mvam::train {

Stage2Options Stage2Options::from(const core::Config& cfg) {
  Stage2Options o;
  read_loop_options(cfg, "stage2.", o);
  read_memory_loss_options(cfg, o);
  o.probe_every = cfg.get_or<int64_t>("stage2.probe_every", o.probe_every);
  o.probe_windows = cfg.get_or<int64_t>("stage2.probe_windows", o.probe_windows);
  o.noise_samples = cfg.get_or<int64_t>("stage2.noise_samples", o.noise_samples);
  o.cache_features = cfg.get_or<bool>("stage2.cache_features", o.cache_features);
  o.feature_cache_gb = cfg.get_or<double>("stage2.feature_cache_gb", o.feature_cache_gb);
  o.cache_min_draws = cfg.get_or<double>("stage2.cache_min_draws", o.cache_min_draws);
  o.optimizer = OptimizerOptions::from(cfg, "stage2");
  o.validate();
  return o;
}

void Stage2Options::validate() const {
  validate_memory_loss_options(*this);
  if (noise_samples < 1) throw Error("stage2.noise_samples must be >= 1");
  if (!(feature_cache_gb >= 0)) throw Error("stage2.feature_cache_gb must be >= 0");
  if (!(cache_min_draws >= 0)) throw Error("stage2.cache_min_draws must be >= 0 (0: always cache)");
  if (probe_every < 0 || probe_windows < 1) throw Error("stage2.probe_every must be >= 0 and stage2.probe_windows >= 1");
  if (probe_every > 0 && (log_every < 1 || probe_every % log_every != 0))
    throw Error("stage2.probe_every = " + std::to_string(probe_every) + " must be a multiple of stage2.log_every = " +
                std::to_string(log_every) + " (probes are logged with the step's metrics)");
  optimizer.validate();
}

std::vector<ParamGroup> freeze_all_except(torch::nn::Module& module, const std::vector<at::Tensor>& trainable) {
  std::unordered_set<const void*> keep;
  for (const auto& t : trainable) keep.insert(t.unsafeGetTensorImpl());
  ParamGroup g{"base", {}, {}, 1.0};
  size_t found = 0;
  for (auto& item : module.named_parameters(/*recurse=*/true)) {
    at::Tensor p = item.value();
    if (keep.count(p.unsafeGetTensorImpl())) {
      p.set_requires_grad(true);
      g.params.push_back(p);
      g.param_names.push_back(item.key());
      ++found;
    } else {
      p.set_requires_grad(false);
    }
  }
  if (found != keep.size())
    throw Error("freeze_all_except: " + std::to_string(keep.size() - found) + " trainable tensor(s) are not parameters of the module");
  if (g.params.empty()) throw Error("freeze_all_except: nothing left to train");
  return {g};
}

void set_normalizer(policy::PolicyModelImpl& model, const TrainingData& data) {
  torch::NoGradGuard no_grad;
  auto& n = model.normalizer;
  const auto a = policy::NormStats::from_data(data.all_actions());
  n->action_mean.copy_(a.mean);
  n->action_std.copy_(a.std);
  if (model.proprio_dim() > 0) {
    at::Tensor p = data.all_proprio();
    if (p.size(1) != model.proprio_dim())
      throw Error("policy.proprio_dim = " + std::to_string(model.proprio_dim()) + " but the data's proprio is " +
                  std::to_string(p.size(1)) + " wide");
    const auto s = policy::NormStats::from_data(p);
    n->proprio_mean.copy_(s.mean);
    n->proprio_std.copy_(s.std);
  }
}

Stage2Task::Stage2Task(policy::PolicyModel model, const TrainingData& data, Stage2Options options, uint64_t seed)
    : model_(std::move(model)),
      data_(data),
      options_(std::move(options)),
      sampler_(data.lengths(), data::WindowOptions()
                                   .context(model_->context_frames())
                                   .horizon(model_->backbone->video_shape().future_frames)
                                   .stride(options_.frame_stride)
                                   .w_eos(model_->memory_config.gate.w_eos())
                                   .seed(seed)
                                   .history_stretch_max(model_->memory_config.history.time_stretch_max())),
      seed_(seed) {
  // The run's device is the model's: the instructions' encodings go there once, each batch every step.
  device_ = model_->parameters().front().device();
  text_ = model_->text_encoder->encode(data.instructions()).to(device_);
  // The probe's windows: fixed for the whole run (and across resumes).
  if (options_.probe_every > 0) {
    // The probe reads histories as recorded.
    const auto probe_options =
        data::WindowOptions(sampler_.options()).seed(core::derive_seed(seed, "stage2/probe")).history_stretch_max(1.0);
    data::WindowSampler probe_sampler(data.lengths(), probe_options);
    probe_windows_ = probe_sampler.sample(0, options_.probe_windows);
  }
  // Frozen work once: the backbone's features when it does not read the memory, and the run draws enough windows
  // for the cache to pay. The run's whole length decides, so a resumed run computes its features as before.
  if (options_.cache_features && !model_->memory_config.in_backbone()) {
    const int64_t draws = options_.max_steps * options_.batch_size;
    if (feature_cache_pays(draws, sampler_.num_frames(), options_.cache_min_draws))
      cache_ = FeatureCache::build(*model_, data, sampler_, text_, seed_,
                                   FeatureCacheOptions{32, options_.feature_cache_gb});
    else
      spdlog::info("stage2: no feature cache: {} steps x {} windows draw {} of {} windows (< stage2.cache_min_draws = "
                   "{} x), so the frozen backbone runs each step instead",
                   options_.max_steps, options_.batch_size, draws, sampler_.num_frames(), options_.cache_min_draws);
  }
}

backbone::BackboneFeatures Stage2Task::features(const std::vector<data::Window>& windows,
                                                const policy::PolicyBatch& pb) {
  if (cache_) return cache_->gather(windows);
  return model_->features(pb, window_feature_noise(*model_->backbone, windows, seed_).to(device_));
}

std::map<std::string, double> Stage2Task::probe() {
  policy::PolicyModelImpl& m = *model_;
  torch::NoGradGuard no_grad;
  m.eval();
  WindowBatch b =
      data_.batch(probe_windows_, m.memory_config.history, m.horizon(), m.memory_config.gate.w_eos()).to(device_);
  policy::PolicyBatch pb;
  pb.context = b.context;
  pb.text = text_.index_select(b.instruction_ids);
  pb.memory = m.has_memory() ? m.compress(b.history) : m.no_memory(b.context.size(0));
  if (m.proprio_dim() > 0) pb.proprio = (b.proprio - m.normalizer->proprio_mean) / m.normalizer->proprio_std;
  const at::Tensor actions = (b.actions - m.normalizer->action_mean) / m.normalizer->action_std;
  const at::Tensor sampled = m.sample_actions(features(probe_windows_, pb), pb, core::derive_seed(seed_, "stage2/probe"));
  m.train();
  return {{"probe_action_err", (sampled - actions).abs().mean().item<double>()},
          {"probe_mean_action_err", actions.abs().mean().item<double>()}};
}

std::vector<ParamGroup> Stage2Task::param_groups() { return freeze_all_except(*model_, model_->stage2_parameters()); }

StepOutput Stage2Task::compute_loss(int64_t step) {
  policy::PolicyModelImpl& m = *model_;
  // Frozen parts run in eval mode; the trained heads in train mode.
  m.autoencoder->eval();
  m.backbone->module()->eval();
  std::vector<data::Window> windows;
  WindowBatch b;
  policy::PolicyBatch pb;
  at::Tensor actions;
  {
    RECORD_USER_SCOPE(kScopeData);
    windows = shard_windows(sampler_, step, options_.batch_size);
    b = data_.batch(windows, m.memory_config.history, m.horizon(), m.memory_config.gate.w_eos(),
                    m.ahead ? m.memory_config.recon.ahead() : 0)
            .to(device_);
    pb.context = b.context;
    pb.text = text_.index_select(b.instruction_ids);
    // Normalised proprio and actions with the statistics stored in the model.
    if (m.proprio_dim() > 0) pb.proprio = (b.proprio - m.normalizer->proprio_mean) / m.normalizer->proprio_std;
    actions = (b.actions - m.normalizer->action_mean) / m.normalizer->action_std;
  }
  if (m.has_memory()) {
    RECORD_USER_SCOPE(kScopeMemory);
    pb.memory = m.compress(m.recap->add_noise(b.history, options_.sigma_clip));
  } else {
    pb.memory = m.no_memory(options_.batch_size);
  }
  backbone::BackboneFeatures f;
  {
    RECORD_USER_SCOPE(kScopeBackbone);
    f = features(windows, pb);
  }
  policy::ActionLoss al;
  {
    RECORD_USER_SCOPE(kScopeDecoder);
    al = m.action_loss(f, pb, actions, c10::nullopt, options_.noise_samples);
  }
  StepOutput out;
  out.loss = al.loss;
  out.metrics["action"] = al.loss.item<double>();
  // Cue Gate loss on the same features (only variants with memory have a gate).
  if (m.has_memory()) {
    RECORD_USER_SCOPE(kScopeMemory);
    memory::CueGateOutput q = m.gate(f, pb);
    at::Tensor eos = memory::cue_gate_loss(q.logits, b.complete, m.memory_config.gate.m_eos());
    out.loss = out.loss + options_.lambda_eos * eos;
    out.metrics["eos"] = eos.item<double>();
  }
  // The look-ahead loss (recon.ahead) keeps the memory foreseeing the next K frames while the heads train.
  if (m.ahead) {
    RECORD_USER_SCOPE(kScopeMemory);
    at::Tensor ahead = memory::ahead_loss(*m.ahead, pb.memory, m.recap->standardize(b.ahead_from),
                                          m.recap->standardize(b.ahead_to));
    out.loss = out.loss + m.memory_config.recon.ahead_lambda() * ahead;
    out.metrics["ahead"] = ahead.item<double>();
  }
  out.samples = options_.batch_size;
  if (options_.probe_every > 0 && (step + 1) % options_.probe_every == 0) {
    const auto p = probe();
    out.metrics.insert(p.begin(), p.end());
  }
  return out;
}

std::string Stage2Task::state_json() const {
  return nlohmann::json{{"sampler", "window"}, {"seed", seed_}, {"frames", sampler_.num_frames()}}.dump();
}

std::string resolve_stage1_checkpoint(const std::string& path, const core::Config& cfg) {
  namespace fs = std::filesystem;
  if (fs::is_regular_file(path)) return path;
  if (!fs::is_directory(path)) throw Error(path + ": no such Stage 1 checkpoint or run folder");
  // The history-agnostic backbones (none; pathway2, whose memory reaches only the decoder: paper §4.5) start from
  // the backbone Stage 1 trained without memory; pathway1 and full from the one trained with it.
  const auto variant = memory::MemoryConfig::from(cfg).variant;
  const bool memoryless = variant == memory::MemoryVariant::kNone || variant == memory::MemoryVariant::kPathway2;
  const std::string phase = (fs::path(path) / (memoryless ? "memoryless" : "memory")).string();
  auto ckpt = latest_checkpoint(phase);
  if (!ckpt) ckpt = latest_checkpoint(path);  // a folder that is itself a phase's run folder
  if (!ckpt)
    throw Error(path + ": no Stage 1 checkpoint in " + phase + "; run `memoryvam train stage1` first");
  return *ckpt;
}

namespace {

// What a warm start contradicts about the recap, with the fix, or nothing. A recap tensor that only the checkpoint
// has (ignored) or only the policy has (fresh) next to a loaded recap means a setting differs: it is named with
// Stage 1's value.
std::optional<std::string> recap_mismatch(const WarmStartReport& ws) {
  // Each optional recap tensor, with the setting as Stage 1 had it when the checkpoint holds the tensor or lacks it.
  static const std::vector<std::array<std::string, 3>> owners = {
      {"recap.input_", "recap.standardize_input = true", "recap.standardize_input = false"},
      {"recap.change_", "recap.change_sum = true", "recap.change_sum = false"},
      {"recap.temporal_pe", "recap.temporal_pe = \"learned\"", "recap.temporal_pe = \"sinusoidal\""}};
  auto is_recap = [](const std::string& n) { return n.rfind("recap.", 0) == 0; };
  auto trained_with = [&](const std::string& n, bool in_checkpoint) {
    std::string setting = "other recap settings (" + n + ")";
    for (const auto& o : owners)
      if (n.rfind(o[0], 0) == 0) setting = o[in_checkpoint ? 1 : 2];
    return "was trained with " + setting + "; set the same value for Stage 2, or retrain Stage 1";
  };
  const bool loaded = std::any_of(ws.loaded.begin(), ws.loaded.end(), is_recap);
  for (const auto& n : ws.ignored)
    if (is_recap(n))
      return loaded ? trained_with(n, true)
                    : std::string("has memory this variant would ignore; give the Stage 1 run folder, whose memoryless "
                                  "phase this variant starts from");
  if (loaded)
    for (const auto& n : ws.initialised)
      if (is_recap(n)) return trained_with(n, false);
  return std::nullopt;
}

// The variant's PolicyModel, warm-started from Stage 1 (its autoencoder gives the latents).
struct Stage2Start {
  policy::PolicyModel model;
  /// The checkpoint brought no recap input statistics (a memoryless Stage 1): train_stage2 sets them from data.
  bool fresh_input_stats = false;
};

Stage2Start stage2_model(const core::Config& cfg, const std::string& stage1_checkpoint, uint64_t seed) {
  core::device_from_config(cfg);  // a GPU that is not there fails here, by name, before any data is read
  core::precision_from_config(cfg);
  core::seed_everything(seed);
  core::require_checkpoint_phase(stage1_checkpoint, core::read_checkpoint_info(stage1_checkpoint), "stage1",
                                 "train stage2 --stage1");
  policy::PolicyModel model(cfg);
  WarmStartReport ws = warm_start(*model, stage1_checkpoint);
  if (ws.loaded.empty())
    throw Error(stage1_checkpoint + ": none of its " + std::to_string(ws.ignored.size()) +
                " weights belong to this policy; give the Stage 1 checkpoint or run folder of the same preset");
  auto has = [](const std::vector<std::string>& names, const std::string& name) {
    return std::find(names.begin(), names.end(), name) != names.end();
  };
  bool fresh_memory_kv = false;
  for (const auto& n : model->backbone->memory_parameter_names())
    fresh_memory_kv = fresh_memory_kv || has(ws.initialised, "backbone." + n);
  if (fresh_memory_kv) model->backbone->init_memory_from_text();
  spdlog::info("stage2: warm start from {}: {} tensors loaded, {} initialised, {} ignored", stage1_checkpoint,
               ws.loaded.size(), ws.initialised.size(), ws.ignored.size());
  // A trained recap keeps the settings it was trained with: a recap tensor on one side only means a setting differs.
  const bool fresh_stats = has(ws.initialised, "recap.input_mean");
  if (const auto mismatch = recap_mismatch(ws)) throw Error(stage1_checkpoint + ": its Recap Compressor " + *mismatch);
  return {model, fresh_stats};
}

TrainSummary train_stage2(core::Config cfg, const Stage2Start& start, const TrainingData& data,
                          const std::string& out_dir, const RunBudget& budget, uint64_t seed) {
  policy::PolicyModel model = start.model;
  Stage2Options opts = Stage2Options::from(cfg);
  if (budget.max_steps > 0) opts.max_steps = budget.max_steps;
  require_training_data(data, model->has_memory(), "stage2");
  // Statistics and vocabulary; the vocabulary goes into the config every checkpoint carries.
  set_normalizer(*model, data);
  if (start.fresh_input_stats) set_recap_input_stats(*model->recap, data);
  policy::set_instructions(cfg, data.instructions());
  model->to(core::device_from_config(cfg));

  Stage2Task task(model, data, opts, seed);
  return run_training(task,
                      trainer_options(opts, out_dir, opts.max_steps, budget.minutes,
                                      "stage2 " + memory::to_string(model->memory_config.variant), budget.group),
                      cfg);
}

uint64_t stage2_seed(const core::Config& cfg) {
  return core::derive_seed(static_cast<uint64_t>(cfg.get_or<int64_t>("run.seed", 0)), "stage2");
}

}  // namespace

TrainSummary run_stage2(const core::Config& cfg, const std::vector<std::string>& files,
                        const std::string& stage1_checkpoint, const std::string& out_dir, const RunBudget& budget) {
  const uint64_t seed = stage2_seed(cfg);
  Stage2Start start = stage2_model(cfg, stage1_checkpoint, seed);
  TrainingDataOptions dopt;
  dopt.embeddings = start.model->has_memory();
  dopt.encoder_name = start.model->frame_encoder->name();
  const TrainingData data = TrainingData::load(files, dopt, &start.model->autoencoder);
  return train_stage2(cfg, start, data, out_dir, budget, seed);
}

TrainSummary run_stage2(const core::Config& cfg, const TrainingData& data, const std::string& stage1_checkpoint,
                        const std::string& out_dir, const RunBudget& budget) {
  const uint64_t seed = stage2_seed(cfg);
  return train_stage2(cfg, stage2_model(cfg, stage1_checkpoint, seed), data, out_dir, budget, seed);
}

}  // namespace mvam::train
