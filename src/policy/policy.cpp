#include "memoryvam/policy/policy.h"

#include <ATen/record_function.h>

#include <algorithm>
#include <chrono>
#include <numeric>

#include <torch/torch.h>

#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/policy/batch_rows.h"

namespace mvam::policy {

namespace {
using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
// A stage's time on a GPU: its queued kernels finish before the clock is read.
double ms_since(Clock::time_point t0, const c10::Device& device) {
  core::synchronize(device);
  return ms_since(t0);
}

// One stage of a call: its wall time added to `ms` (on a GPU once its kernels are done), and its RecordFunction user
// scope open while it runs (free unless a census listens).
class Stage {
 public:
  Stage(const char* scope, double& ms, const c10::Device& device)
      : scope_(at::RecordScope::USER_SCOPE), ms_(ms), device_(device), t0_(Clock::now()) {
    if (scope_.isActive()) scope_.before(scope);
  }
  ~Stage() { ms_ += ms_since(t0_, device_); }
  Stage(const Stage&) = delete;
  Stage& operator=(const Stage&) = delete;

 private:
  at::RecordFunction scope_;
  double& ms_;
  c10::Device device_;
  Clock::time_point t0_;
};

std::string toml_string(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    if (c == '\n') { out += "\\n"; continue; }
    out += c;
  }
  return out + "\"";
}

// Rows [begin, end) of a batch's tensor; undefined stays undefined.
at::Tensor rows_of(const at::Tensor& t, int64_t begin, int64_t end) {
  return t.defined() ? t.slice(0, begin, end) : t;
}

PolicyBatch rows_of(const PolicyBatch& b, int64_t begin, int64_t end) {
  PolicyBatch r;
  r.context = rows_of(b.context, begin, end);
  r.text = {rows_of(b.text.tokens, begin, end), rows_of(b.text.mask, begin, end), rows_of(b.text.pooled, begin, end)};
  r.memory = {rows_of(b.memory.tokens, begin, end), rows_of(b.memory.mask, begin, end)};
  r.proprio = rows_of(b.proprio, begin, end);
  return r;
}

backbone::BackboneFeatures rows_of(const backbone::BackboneFeatures& f, int64_t begin, int64_t end) {
  backbone::BackboneFeatures r{rows_of(f.frame_tokens, begin, end), {}, rows_of(f.pooled, begin, end)};
  for (const at::Tensor& t : f.layer_tokens) r.layer_tokens.push_back(rows_of(t, begin, end));
  return r;
}

// The parts of a batch, in row order, as one.
at::Tensor cat_rows(const std::vector<at::Tensor>& parts) { return torch::cat(parts, 0); }

backbone::BackboneFeatures cat_rows(const std::vector<backbone::BackboneFeatures>& parts) {
  const auto field = [&](auto get) {
    std::vector<at::Tensor> v;
    for (const auto& p : parts) v.push_back(get(p));
    return v[0].defined() ? torch::cat(v, 0) : at::Tensor();
  };
  backbone::BackboneFeatures f;
  f.frame_tokens = field([](const auto& p) { return p.frame_tokens; });
  f.pooled = field([](const auto& p) { return p.pooled; });
  for (size_t l = 0; l < parts[0].layer_tokens.size(); ++l)
    f.layer_tokens.push_back(field([l](const auto& p) { return p.layer_tokens[l]; }));
  return f;
}

// The batch threads a policy on `device` gets for PolicyConfig::batch_threads = `requested`. The default leaves
// the rows on the caller where libtorch already runs several intra-op threads (they would compete for the cores).
int resolve_batch_threads(int64_t requested, const c10::Device& device) {
  if (!device.is_cpu()) return 1;
  if (requested > 0) return static_cast<int>(requested);
  return at::get_num_threads() > 1 ? 1 : core::default_row_threads();
}
}  // namespace

template <class Fn>
auto Policy::by_rows(int64_t rows, const Fn& fn) {
  using Result = decltype(fn(int64_t{0}, int64_t{0}));
  core::RowWorkers& w = *workers_;
  if (w.parts(rows) == 1) return fn(0, rows);
  std::vector<Result> parts(static_cast<size_t>(w.parts(rows)));
  const int used =
      w.run(rows, [&](int part, int64_t begin, int64_t end) { parts[static_cast<size_t>(part)] = fn(begin, end); });
  parts.resize(static_cast<size_t>(used));  // fewer when another thread held the workers
  return cat_rows(parts);
}

void Policy::set_batch_threads(int64_t threads) {
  if (threads < 0) throw Error("Policy::set_batch_threads: threads must be at least 0 (0: the default)");
  config_.batch_threads = threads;
  workers_ = std::make_shared<core::RowWorkers>(resolve_batch_threads(threads, model_->device()));
}

StageTiming& StageTiming::operator+=(const StageTiming& o) {
  preprocess_ms += o.preprocess_ms;
  frame_encoder_ms += o.frame_encoder_ms;
  memory_ms += o.memory_ms;
  backbone_ms += o.backbone_ms;
  action_ms += o.action_ms;
  gate_ms += o.gate_ms;
  postprocess_ms += o.postprocess_ms;
  total_ms += o.total_ms;
  return *this;
}

PolicyConfig PolicyConfig::from(const core::Config& cfg, int64_t horizon) {
  PolicyConfig c;
  c.replan_every = cfg.get_or<int64_t>("policy.replan_every", c.replan_every);
  c.max_steps = cfg.get_or<int64_t>("policy.max_steps", c.max_steps);
  c.frame_stride = cfg.get_or<int64_t>("policy.frame_stride", c.frame_stride);
  c.batch_threads = cfg.get_or<int64_t>("policy.batch_threads", c.batch_threads);
  c.tau = cfg.get_or<double>("cue_gate.tau", c.tau);
  c.seed = static_cast<uint64_t>(cfg.get_or<int64_t>("run.seed", 0));
  if (c.replan_every < 1 || c.replan_every > horizon)
    throw Error("policy.replan_every = " + std::to_string(c.replan_every) + " must lie in [1, H_a = " +
                std::to_string(horizon) + "]");
  if (c.max_steps < 1) throw Error("policy.max_steps must be at least 1");
  if (c.frame_stride < 1) throw Error("policy.frame_stride must be at least 1");
  if (c.batch_threads < 0 || c.batch_threads > 1024)
    throw Error("policy.batch_threads = " + std::to_string(c.batch_threads) +
                " must lie in [0, 1024] (0: as many as the machine gives this process)");
  if (!(c.tau > 0 && c.tau <= 1)) throw Error("cue_gate.tau must lie in (0, 1]");
  return c;
}

void set_instructions(core::Config& cfg, const std::vector<std::string>& instructions) {
  std::string v = "[";
  for (size_t i = 0; i < instructions.size(); ++i) v += (i ? ", " : "") + toml_string(instructions[i]);
  cfg.set("policy.instructions=" + v + "]", /*allow_new=*/true);
}

struct Policy::Prepared {
  ProcessedBatch processed;
  backbone::TextEncoding text;
};

Policy::Policy(PolicyConfig config, PolicyModel model, PolicyProcessor processor)
    : config_(config), model_(std::move(model)), processor_(std::move(processor)),
      workers_(std::make_shared<core::RowWorkers>(resolve_batch_threads(config_.batch_threads, model_->device()))) {
  model_->eval();
  if (processor_.options().action_dim() != model_->action_dim())
    throw Error("policy: processor action_dim differs from the model's");
  if (processor_.options().proprio_dim() != model_->proprio_dim())
    throw Error("policy: processor proprio_dim = " + std::to_string(processor_.options().proprio_dim()) +
                " differs from policy.proprio_dim = " + std::to_string(model_->proprio_dim()));
}

static ProcessorOptions processor_options(const core::Config& cfg, PolicyModel& model) {
  const int64_t side = model->autoencoder->options.image_size();
  return ProcessorOptions().image_height(side).image_width(side).proprio_dim(model->proprio_dim())
      .action_dim(model->action_dim());
}

Policy Policy::from_config(const core::Config& cfg, std::vector<std::string> instructions) {
  const c10::Device device = core::device_from_config(cfg);
  PolicyModel model(cfg);
  model->to_device(device);
  PolicyProcessor proc(processor_options(cfg, model), NormStats::identity(model->action_dim()),
                       NormStats::identity(model->proprio_dim()), std::move(instructions));
  Policy p(PolicyConfig::from(cfg, model->horizon()), model, proc);
  core::Config resolved = cfg;
  set_instructions(resolved, p.processor_.instructions());
  p.config_toml_ = resolved.to_toml();
  return p;
}

Policy Policy::load(const std::string& checkpoint_path, const std::vector<std::string>& runtime_overrides) {
  const core::CheckpointInfo info = core::read_checkpoint_info(checkpoint_path);
  core::require_checkpoint_phase(checkpoint_path, info, "stage2", "a policy");
  core::Config cfg = core::Config::from_string(info.config_toml, checkpoint_path);
  // Where the policy runs is this machine's choice, not the training run's: the CPU unless an override says.
  cfg.set("run.device=\"cpu\"", /*allow_new=*/true);
  // Only the runtime's own settings may change: the weights were trained for everything else.
  // recap.shuffle_history is the shuffled-memory control: the same weights reading a permuted history.
  static const std::vector<std::string> kRuntimeKeys = {"policy.replan_every", "policy.max_steps",
                                                        "policy.batch_threads", "cue_gate.tau",
                                                        "recap.shuffle_history", "run.device"};
  for (const auto& o : runtime_overrides) {
    const size_t eq = o.find('=');
    if (eq == std::string::npos) throw Error("policy override \"" + o + "\" must read key=value");
    std::string key = o.substr(0, eq);
    key.erase(key.find_last_not_of(" \t") + 1);
    key.erase(0, key.find_first_not_of(" \t"));
    if (std::find(kRuntimeKeys.begin(), kRuntimeKeys.end(), key) == kRuntimeKeys.end())
      throw Error("cannot override \"" + key + "\" when loading a policy: only policy.replan_every, " +
                  "policy.max_steps, policy.batch_threads, cue_gate.tau, recap.shuffle_history and run.device change "
                  "at run time; retrain to change the rest");
    if (key == "recap.shuffle_history" && !memory::MemoryConfig::from(cfg).enabled())
      throw Error(checkpoint_path + ": the shuffled-memory control needs a checkpoint with memory, but its run.variant "
                  "is \"none\"");
    cfg.set(key + "=" + o.substr(eq + 1),
            /*allow_new=*/key == "recap.shuffle_history" || key == "run.device" || key == "policy.batch_threads");
  }
  const c10::Device device = core::device_from_config(cfg);  // a GPU that is not there fails here, by name
  PolicyModel model(cfg);
  core::load_checkpoint(checkpoint_path, *model, nullptr, /*restore_rng=*/false);
  // The processor normalises on the CPU, with the statistics the checkpoint carries.
  const auto& n = model->normalizer;
  PolicyProcessor proc(processor_options(cfg, model), NormStats{n->action_mean.clone(), n->action_std.clone()},
                       NormStats{n->proprio_mean.clone(), n->proprio_std.clone()},
                       cfg.get_or<std::vector<std::string>>("policy.instructions", {}));
  model->to_device(device);
  Policy p(PolicyConfig::from(cfg, model->horizon()), model, proc);
  p.config_toml_ = info.config_toml;
  return p;
}

void Policy::save(const std::string& path) const {
  // The processor's statistics go into the normalizer buffers so that they travel with the weights.
  {
    torch::NoGradGuard no_grad;
    auto& n = model_->normalizer;
    n->action_mean.copy_(processor_.action_stats().mean);
    n->action_std.copy_(processor_.action_stats().std);
    if (model_->proprio_dim() > 0) {
      n->proprio_mean.copy_(processor_.proprio_stats().mean);
      n->proprio_std.copy_(processor_.proprio_stats().std);
    }
  }
  core::CheckpointInfo info;
  info.config_toml = config_toml_;
  core::save_checkpoint(path, *model_, nullptr, info);
}

int64_t Policy::horizon() const { return model_->horizon(); }
int64_t Policy::steps_seen() const { return state_ ? state_->steps : 0; }

void Policy::reset(int64_t batch) {
  if (batch < 1) throw Error("Policy::reset: batch must be at least 1");
  state_ = std::make_unique<PolicyEpisodeState>();
  if (model_->has_memory()) {
    const auto& h = model_->memory_config.history;
    state_->memory = std::make_unique<memory::StreamingRecap>(model_->recap, h.t_hist(), h.overflow());
  }
  batch_ = episodes_ = batch;
  rows_.resize(static_cast<size_t>(batch));
  std::iota(rows_.begin(), rows_.end(), 0);
  rows_index_ = at::Tensor();  // every row: kept() and prepare() need no index
  calls_ = 0;
}

void Policy::keep_rows(const std::vector<int64_t>& rows) {
  if (!state_) throw Error("Policy::keep_rows: call reset(B) first");
  if (rows.empty()) throw Error("Policy::keep_rows: keep at least one row (call reset() for new episodes)");
  // Positions of the kept rows among the rows computed now.
  std::vector<int64_t> positions;
  size_t at = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    if (i > 0 && rows[i] <= rows[i - 1])
      throw Error("Policy::keep_rows: rows must be strictly increasing, got " + std::to_string(rows[i - 1]) +
                  " before " + std::to_string(rows[i]));
    while (at < rows_.size() && rows_[at] < rows[i]) ++at;
    if (at == rows_.size() || rows_[at] != rows[i])
      throw Error("Policy::keep_rows: row " + std::to_string(rows[i]) + " is not one of the rows still computed");
    positions.push_back(static_cast<int64_t>(at));
  }
  if (positions.size() == rows_.size()) return;
  const at::Tensor index = torch::tensor(positions, torch::kLong).to(model_->device());
  for (auto& f : state_->recent_frames) {
    f.image = f.image.index_select(0, index);
    if (f.latent.defined()) f.latent = f.latent.index_select(0, index);
  }
  rows_ = rows;
  rows_index_ = torch::tensor(rows, torch::kLong).to(model_->device());
  batch_ = static_cast<int64_t>(rows.size());
}

at::Tensor Policy::kept(const at::Tensor& whole) const {
  return batch_ == episodes_ ? whole : gather_rows(whole, rows_index_);
}

backbone::TextEncoding Policy::encode_text(const std::vector<std::string>& instructions) {
  std::vector<at::Tensor> tokens, masks, pooled;
  for (const auto& s : instructions) {
    auto it = text_cache_.find(s);
    if (it == text_cache_.end()) it = text_cache_.emplace(s, model_->text_encoder->encode({s}).to(model_->device())).first;
    tokens.push_back(it->second.tokens);
    masks.push_back(it->second.mask);
    pooled.push_back(it->second.pooled);
  }
  return {torch::cat(tokens), torch::cat(masks), torch::cat(pooled)};
}

Policy::Prepared Policy::prepare(const std::vector<PolicyObservation>& observations,
                                 const std::vector<std::string>& instructions, StageTiming& timing) {
  if (!state_) throw Error("policy: call reset() (or reset(B)) before the first observation of an episode");
  if (static_cast<int64_t>(observations.size()) != batch_)
    throw Error("policy: got " + std::to_string(observations.size()) + " observations but reset() was called for " +
                std::to_string(batch_) + " environment(s)");
  c10::InferenceMode inference;  // cheaper than NoGradGuard; runtime tensors never need autograd
  Prepared p;
  const c10::Device device = model_->device();
  {
    // Validate and normalise.
    Stage stage(kScopePreprocess, timing.preprocess_ms, device);
    p.processed = processor_.preprocess(observations, instructions);
    p.processed.images = p.processed.images.to(device);
    if (p.processed.proprio.defined()) p.processed.proprio = p.processed.proprio.to(device);
    p.text = encode_text(instructions);
  }
  at::Tensor x;
  {
    // Frozen frame encoder: the history entry x_t (the backbone latent waits until a context needs the frame).
    Stage stage(kScopeFrameEncoder, timing.frame_encoder_ms, device);
    const at::Tensor& images = p.processed.images;
    x = by_rows(batch_, [&](int64_t b, int64_t e) { return model_->embed_frames(images.slice(0, b, e)); });
  }
  if (state_->memory) {
    // Streaming memory sees every frame; it keeps reset()'s rows, so the rows keep_rows() dropped get zeros.
    Stage stage(kScopeMemory, timing.memory_ms, device);
    state_->memory->append(batch_ == episodes_ ? x : scatter_rows(x, rows_index_, episodes_));
  }
  // Recent frames: enough to pick r of them at the configured stride.
  state_->recent_frames.push_back({p.processed.images, at::Tensor()});
  const size_t keep = static_cast<size_t>((model_->context_frames() - 1) * config_.frame_stride + 1);
  while (state_->recent_frames.size() > keep) state_->recent_frames.pop_front();
  state_->steps += 1;
  return p;
}

StageTiming Policy::observe_batch(const std::vector<PolicyObservation>& observations,
                                  const std::vector<std::string>& instructions) {
  const auto t0 = Clock::now();
  StageTiming timing;
  prepare(observations, instructions, timing);
  timing.total_ms = ms_since(t0);
  return timing;
}

void Policy::encode_context_latents(const std::vector<int64_t>& frames) {
  // The picked frames that have no latent yet go through the autoencoder as one batch [m·B, 3, H, W].
  std::vector<int64_t> missing;
  for (int64_t i : frames)
    if (!state_->recent_frames[i].latent.defined() && std::find(missing.begin(), missing.end(), i) == missing.end())
      missing.push_back(i);
  if (missing.empty()) return;
  std::vector<at::Tensor> images;
  for (int64_t i : missing) images.push_back(state_->recent_frames[i].image);
  const at::Tensor all = torch::cat(images, 0);
  const std::vector<at::Tensor> latents =
      by_rows(all.size(0), [&](int64_t b, int64_t e) { return model_->frame_latents(all.slice(0, b, e)); })
          .split(batch_, 0);
  for (size_t j = 0; j < missing.size(); ++j) state_->recent_frames[missing[j]].latent = latents[j];
}

Policy::CallInputs Policy::call_inputs(const std::vector<PolicyObservation>& observations,
                                      const std::vector<std::string>& instructions, StageTiming& timing) {
  Prepared p = prepare(observations, instructions, timing);
  c10::InferenceMode inference;
  CallInputs in;
  const c10::Device device = model_->device();
  {
    // G of everything observed so far (all-false when memory is off).
    Stage stage(kScopeMemory, timing.memory_ms, device);
    if (state_->memory) {
      const memory::RecapOutput g = state_->memory->memory();
      in.batch.memory = {kept(g.tokens), kept(g.mask)};
    } else {
      in.batch.memory = model_->no_memory(batch_);
    }
  }
  {
    // Context: r frames, every frame_stride-th back from the newest; before enough frames exist the oldest repeats.
    Stage stage(kScopeFrameEncoder, timing.frame_encoder_ms, device);
    const int64_t r = model_->context_frames(), n = static_cast<int64_t>(state_->recent_frames.size());
    std::vector<int64_t> picked;
    for (int64_t i = 0; i < r; ++i) picked.push_back(std::max<int64_t>(0, n - 1 - (r - 1 - i) * config_.frame_stride));
    encode_context_latents(picked);
    std::vector<at::Tensor> ctx;
    for (int64_t i : picked) ctx.push_back(state_->recent_frames[i].latent);
    in.batch.context = torch::stack(ctx, 1);
  }
  in.batch.text = p.text;
  in.batch.proprio = p.processed.proprio;
  // This call's noise: the same draws whether the episode is planned alone or in a batch with others.
  const uint64_t call_seed = core::derive_seed(config_.seed, "policy.call." + std::to_string(calls_));
  in.feature_seed = core::derive_seed(call_seed, "features");
  in.action_seed = core::derive_seed(call_seed, "actions");
  return in;
}

Policy::Planned Policy::plan(const PolicyBatch& batch, const at::Tensor& feature_noise, const at::Tensor& action_noise,
                             StageTiming& timing) {
  c10::InferenceMode inference;
  Planned out;
  const c10::Device device = model_->device();
  backbone::BackboneFeatures features;
  {
    // Backbone features at the fixed feature noise level (Pathway 1).
    Stage stage(kScopeBackbone, timing.backbone_ms, device);
    features = by_rows(batch.context.size(0), [&](int64_t b, int64_t e) {
      return model_->features(rows_of(batch, b, e), feature_noise.slice(0, b, e));
    });
  }
  {
    // Action chunk (Pathway 2), normalised.
    Stage stage(kScopeAction, timing.action_ms, device);
    out.actions = by_rows(batch.context.size(0), [&](int64_t b, int64_t e) {
                    return model_->sample_actions(rows_of(features, b, e), rows_of(batch, b, e),
                                                  action_noise.slice(0, b, e));
                  }).to(torch::kCPU, torch::kFloat);
  }
  // Cue Gate. What leaves plan() is on the CPU, whatever device computed it.
  Stage stage(kScopeGate, timing.gate_ms, device);
  if (model_->has_memory()) {
    out.completion = model_->gate(features, batch).prob.to(torch::kCPU, torch::kFloat);
    const auto cpu = [](const at::Tensor& t) { return t.to(torch::kCPU); };
    out.gate_inputs = {cpu(features.pooled), cpu(batch.memory.tokens), cpu(batch.memory.mask), cpu(batch.text.pooled)};
  } else {
    out.completion = torch::zeros({batch.context.size(0)}, torch::kFloat);
  }
  return out;
}

at::Tensor Policy::finish_call(const at::Tensor& normalised, StageTiming& timing) {
  at::Tensor actions;
  {
    Stage stage(kScopePostprocess, timing.postprocess_ms, c10::Device(c10::kCPU));
    actions = processor_.unnormalize_actions(normalised);
    check_finite(actions, "policy actions (model output)");
  }
  ++calls_;
  return actions;
}

BatchPolicyOutput Policy::infer_batch(const std::vector<PolicyObservation>& observations,
                                      const std::vector<std::string>& instructions) {
  const auto t_start = Clock::now();
  BatchPolicyOutput out;
  const CallInputs in = call_inputs(observations, instructions, out.timing);
  c10::InferenceMode inference;
  // The whole batch's draws, so that a kept row gets the noise it would have got with every row computed.
  const at::Tensor feature_noise =
      kept(model_->backbone->feature_noise(episodes_, in.feature_seed)).to(in.batch.context.device());
  Planned planned = plan(in.batch, feature_noise, kept(model_->action_noise(episodes_, in.action_seed)), out.timing);
  out.actions = finish_call(planned.actions, out.timing);
  out.completion = planned.completion;
  out.gate_inputs = planned.gate_inputs;
  out.timing.total_ms = ms_since(t_start);
  return out;
}

std::vector<PolicyOutput> Policy::infer_rows(const std::vector<Policy*>& policies,
                                             const std::vector<PolicyObservation>& observations,
                                             const std::vector<std::string>& instructions) {
  const auto t_start = Clock::now();
  const size_t n = policies.size();
  if (n == 0 || observations.size() != n || instructions.size() != n)
    throw Error("Policy::infer_rows: give one observation and one instruction per policy (got " + std::to_string(n) +
                " policies, " + std::to_string(observations.size()) + " observations, " +
                std::to_string(instructions.size()) + " instructions)");
  for (const Policy* p : policies) {
    if (p->model_.ptr() != policies[0]->model_.ptr())
      throw Error("Policy::infer_rows: the policies must share one model (copies of one loaded policy)");
    if (p->batch_ != 1) throw Error("Policy::infer_rows: every policy must be reset(1): one episode per row");
  }
  // Per row: preprocessing, frame encoder, memory and context, each on its own episode state.
  std::vector<StageTiming> timing(n);
  std::vector<CallInputs> in;
  for (size_t i = 0; i < n; ++i) in.push_back(policies[i]->call_inputs({observations[i]}, {instructions[i]}, timing[i]));
  c10::InferenceMode inference;
  Policy& first = *policies[0];
  PolicyBatch batch;
  std::vector<at::Tensor> ctx, tokens, token_mask, pooled, g, g_mask, proprio, feature_noise, action_noise;
  for (size_t i = 0; i < n; ++i) {
    const PolicyBatch& b = in[i].batch;
    ctx.push_back(b.context);
    tokens.push_back(b.text.tokens);
    token_mask.push_back(b.text.mask);
    pooled.push_back(b.text.pooled);
    g.push_back(b.memory.tokens);
    g_mask.push_back(b.memory.mask);
    if (b.proprio.defined()) proprio.push_back(b.proprio);
    feature_noise.push_back(first.model_->backbone->feature_noise(1, in[i].feature_seed));
    action_noise.push_back(first.model_->action_noise(1, in[i].action_seed));
  }
  batch.context = torch::cat(ctx);
  batch.text = {torch::cat(tokens), torch::cat(token_mask), torch::cat(pooled)};
  batch.memory = {torch::cat(g), torch::cat(g_mask)};
  if (!proprio.empty()) batch.proprio = torch::cat(proprio);
  // One batched pass for the backbone, the action decoder and the gate.
  StageTiming shared;
  const Planned planned =
      first.plan(batch, torch::cat(feature_noise).to(batch.context.device()), torch::cat(action_noise), shared);
  std::vector<PolicyOutput> out(n);
  for (size_t i = 0; i < n; ++i) {
    // Each row reports its own stages and the batch's shared ones.
    timing[i].backbone_ms += shared.backbone_ms;
    timing[i].action_ms += shared.action_ms;
    timing[i].gate_ms += shared.gate_ms;
    out[i].actions = policies[i]->finish_call(planned.actions.narrow(0, static_cast<int64_t>(i), 1), timing[i])[0];
    out[i].completion = planned.completion[static_cast<int64_t>(i)].item<double>();
    timing[i].total_ms = ms_since(t_start);
    out[i].timing = timing[i];
  }
  return out;
}

PolicyOutput Policy::infer(const PolicyObservation& observation, const std::string& instruction) {
  if (batch_ != 1)
    throw Error("Policy::infer serves one environment; call reset(1) or use infer_batch for " +
                std::to_string(batch_) + " environments");
  BatchPolicyOutput b = infer_batch({observation}, {instruction});
  return {b.actions[0], b.completion[0].item<double>(), b.timing};
}

}  // namespace mvam::policy
