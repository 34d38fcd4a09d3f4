#include "memoryvam/train/trainer.h"

#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"
#include "memoryvam/core/metrics.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/core/safetensors.h"
#include "memoryvam/core/temp_path.h"
#include "memoryvam/dist/data_parallel.h"

namespace mvam::train {

namespace fs = std::filesystem;

namespace {

constexpr const char* kCheckpointDir = "checkpoints";
constexpr const char* kPrefix = "step_";
constexpr const char* kSuffix = ".safetensors";

/// Steps of the checkpoint files in a folder, ascending.
std::vector<std::pair<int64_t, std::string>> list_checkpoints(const std::string& run_dir) {
  std::vector<std::pair<int64_t, std::string>> out;
  fs::path dir = fs::path(run_dir) / kCheckpointDir;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    const std::string pre = kPrefix, suf = kSuffix;
    if (name.size() <= pre.size() + suf.size() || name.compare(0, pre.size(), pre) != 0 ||
        name.compare(name.size() - suf.size(), suf.size(), suf) != 0)
      continue;
    const std::string digits = name.substr(pre.size(), name.size() - pre.size() - suf.size());
    if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    out.emplace_back(std::stoll(digits), e.path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

/// Drops metrics lines whose step is past `step` (they belong to work a killed run did after its checkpoint).
void truncate_metrics(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::ostringstream kept;
  std::string line;
  bool dropped = false;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    try {
      auto j = nlohmann::json::parse(line);
      if (j.contains("step") && j["step"].get<int64_t>() > step) {
        dropped = true;
        continue;
      }
    } catch (const std::exception&) {
      dropped = true;  // a torn last line of a killed run
      continue;
    }
    kept << line << '\n';
  }
  in.close();
  if (dropped) core::write_file_atomic(path, kept.str());
}

/// Writes the checkpoint for `step` and deletes all but the newest `keep`.
std::string save_step(TrainTask& task, const GroupedOptimizer& opt, const TrainerOptions& o, const core::Config& cfg,
                      int64_t step, int64_t world_size) {
  const std::string dir = (fs::path(o.run_dir) / kCheckpointDir).string();
  core::make_dirs(dir);
  const std::string path = (fs::path(dir) / checkpoint_name(step)).string();
  core::CheckpointInfo info;
  info.step = step;
  info.config_toml = cfg.to_toml();
  nlohmann::json extra;
  extra["task"] = nlohmann::json::parse(task.state_json());
  extra["label"] = o.label;
  extra["world_size"] = world_size;  // a resume must split each batch the same way
  info.extra_json = extra.dump();
  core::save_checkpoint(path, task.module(), &opt.adamw(), info);
  auto all = list_checkpoints(o.run_dir);
  const int64_t keep = std::max<int64_t>(1, o.keep_checkpoints);
  for (int64_t i = 0; i + keep < static_cast<int64_t>(all.size()); ++i) {
    if (o.keep_every > 0 && all[static_cast<size_t>(i)].first % o.keep_every == 0) continue;
    std::error_code ec;
    fs::remove(all[static_cast<size_t>(i)].second, ec);
  }
  return path;
}

}  // namespace

std::string checkpoint_name(int64_t step) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%s%08lld%s", kPrefix, static_cast<long long>(step), kSuffix);
  return buf;
}

std::optional<std::string> latest_checkpoint(const std::string& run_dir) {
  auto all = list_checkpoints(run_dir);
  if (all.empty()) return std::nullopt;
  return all.back().second;
}

namespace {

/// The world size a checkpoint was written by (1 for checkpoints from before data-parallel training).
int64_t checkpoint_world_size(const core::CheckpointInfo& info) {
  auto extra = nlohmann::json::parse(info.extra_json, nullptr, /*allow_exceptions=*/false);
  if (extra.is_object() && extra.contains("world_size") && extra["world_size"].is_number_integer())
    return extra["world_size"].get<int64_t>();
  return 1;
}

/// Every parameter the optimizer updates, in its order (the same on every rank).
std::vector<at::Tensor> trainable(const GroupedOptimizer& opt) {
  std::vector<at::Tensor> out;
  for (const auto& g : opt.groups()) out.insert(out.end(), g.params.begin(), g.params.end());
  return out;
}

}  // namespace

TrainSummary run_training(TrainTask& task, const TrainerOptions& o, const core::Config& cfg) {
  if (o.run_dir.empty()) throw Error("run_training: run_dir is empty; pass --out DIR");
  if (o.max_steps < 0) throw Error("run_training: max_steps must be >= 0");
  const int64_t world = o.group ? o.group->size() : 1;
  const c10::Device device = core::device_from_config(cfg);
  const core::Precision precision = core::precision_from_config(cfg);
  const bool writer = !o.group || o.group->rank() == 0;
  const std::string metrics_path = (fs::path(o.run_dir) / "metrics.jsonl").string();
  // The folder's housekeeping is rank 0's; the others look at it once it is done.
  if (writer) {
    core::make_dirs(o.run_dir);
    core::remove_stale_temporaries((fs::path(o.run_dir) / kCheckpointDir).string());  // a killed save's .tmp.<pid>
    cfg.write((fs::path(o.run_dir) / "config.toml").string());
    if (!o.resume) {
      std::error_code ec;
      fs::remove_all(fs::path(o.run_dir) / kCheckpointDir, ec);
      fs::remove(metrics_path, ec);
    }
  }
  if (o.group) o.group->barrier();

  // Resume: weights, optimizer moments, RNG and the task's sampler position from the newest checkpoint.
  TrainSummary summary;
  std::optional<std::string> resume_from = o.resume ? latest_checkpoint(o.run_dir) : std::nullopt;
  core::CheckpointInfo resumed;
  if (resume_from) {
    resumed = core::load_checkpoint(*resume_from, task.module(), nullptr, /*restore_rng=*/false);
    // A budget below what the folder already holds cannot be honoured: say so instead of reporting that step.
    if (resumed.step > o.max_steps)
      throw Error(fmt::format("{}: {} already holds step {}, beyond the budget of {} steps; give --max-steps >= {} "
                              "or another --out",
                              o.label, o.run_dir, resumed.step, o.max_steps, resumed.step));
    const int64_t saved_world = checkpoint_world_size(resumed);
    if (saved_world != world)
      throw Error(fmt::format("{}: {} was written by a run of {} process(es) and this run has {}: each step's batch "
                              "is split over the processes, so resuming with another count would not continue the "
                              "same run; resume with --nproc {} (or WORLD_SIZE={}), or start another --out",
                              o.label, *resume_from, saved_world, world, saved_world, saved_world));
  }
  GroupedOptimizer opt(task.param_groups(), o.optimizer);
  if (resume_from) {
    // Second pass restores optimizer state and RNG now that the optimizer exists (weights are reloaded too).
    resumed = core::load_checkpoint(*resume_from, task.module(), &opt.adamw(), /*restore_rng=*/true);
    auto extra = nlohmann::json::parse(resumed.extra_json, nullptr, /*allow_exceptions=*/false);
    if (extra.is_object() && extra.contains("task")) task.load_state_json(extra["task"].dump());
    if (writer) truncate_metrics(metrics_path, resumed.step);
    summary.start_step = resumed.step;
    summary.last_checkpoint = *resume_from;
    spdlog::info("{}: resumed from {} at step {}", o.label, *resume_from, resumed.step);
  }
  // Data-parallel: the ranks must start from the same step and the same weights.
  std::unique_ptr<dist::DataParallel> dp;
  if (o.group) {
    dp = std::make_unique<dist::DataParallel>(o.group, trainable(opt));
    std::vector<at::Tensor> start;
    for (const auto& p : task.module().parameters()) start.push_back(p);
    start.push_back(at::tensor({static_cast<double>(summary.start_step)}, at::kDouble));
    dp->check_same(start, "weights or resume steps");
  }
  std::optional<core::MetricsWriter> metrics;
  if (writer) metrics.emplace(metrics_path);
  spdlog::info("{}: {} trainable parameters in {} group(s), {} -> {} steps{}", o.label, opt.num_trainable(),
               opt.groups().size(), summary.start_step, o.max_steps,
               dp ? fmt::format(", data-parallel over {} ranks", world) : "");
  auto save = [&](int64_t step) {
    if (writer) return save_step(task, opt, o, cfg, step, world);
    return (fs::path(o.run_dir) / kCheckpointDir / checkpoint_name(step)).string();
  };

  // The loop: one batch, one backward, one AdamW step; checkpoints on schedule and when the budget ends.
  int64_t step = summary.start_step;
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  const double comm0 = dp ? dp->comm_seconds() : 0.0;
  int64_t samples = 0;
  std::optional<core::Progress> bar;
  if (writer) bar.emplace(o.label, std::max<int64_t>(0, o.max_steps - step), "step");
  task.module().train(true);
  while (step < o.max_steps) {
    const bool spent = o.minutes > 0.0 && elapsed() >= o.minutes * 60.0;
    if (dp ? dp->any(spent) : spent) {
      spdlog::info("{}: time budget of {} min spent at step {}", o.label, o.minutes, step);
      break;
    }
    opt.zero_grad();
    StepOutput out;
    {
      std::optional<core::BatchShardGuard> shard;
      if (dp) shard.emplace(dp->shard());
      core::AutocastGuard autocast(precision, device);  // bf16 forward on CUDA (train.precision); else nothing
      out = task.compute_loss(step);
    }
    if (!out.loss.defined() || out.loss.numel() != 1)
      throw Error(o.label + ": compute_loss must return a scalar loss (step " + std::to_string(step) + ")");
    out.loss.backward();
    // The global batch's loss (the mean of the ranks' equal-sized shards), then the same gradients everywhere.
    const double loss = dp ? dp->mean({out.loss.item<double>()})[0] : out.loss.item<double>();
    if (!std::isfinite(loss))
      throw Error(o.label + ": loss is not finite at step " + std::to_string(step) + "; lower the lr or check the data");
    if (dp) dp->average_gradients();
    const double grad_norm = opt.step(step);
    task.after_step(step);
    ++step;
    samples += out.samples * world;
    summary.losses.push_back(loss);
    summary.last_loss = loss;

    // Log: the loss terms plus lr, gradient norm and throughput (each term's mean over the ranks).
    if (o.log_every > 0 && (step % o.log_every == 0 || step == o.max_steps)) {
      auto values = out.metrics;
      if (dp) {
        std::vector<double> v;
        for (const auto& kv : values) v.push_back(kv.second);
        v = dp->mean(v);
        size_t i = 0;
        for (auto& kv : values) kv.second = v[i++];
        values["comm_share"] = (dp->comm_seconds() - comm0) / std::max(1e-9, elapsed());
      }
      values["loss"] = loss;
      values["lr"] = opt.base_lr(step - 1);
      values["grad_norm"] = grad_norm;
      values["samples_per_s"] = samples / std::max(1e-9, elapsed());
      if (metrics) metrics->log(step, values);
    }
    if (o.on_step) o.on_step(step);
    const bool scheduled = o.checkpoint_every > 0 && step % o.checkpoint_every == 0 && step < o.max_steps;
    if (scheduled) summary.last_checkpoint = save(step);
    // SIGINT / SIGTERM (on any rank): keep the step just finished, then stop (interrupt.h).
    const int signal = core::stop_signal();
    if (dp ? dp->any(signal != 0) : signal != 0) {
      if (!scheduled) summary.last_checkpoint = save(step);
      if (dp) dp->group().barrier();
      spdlog::warn("{}: stopping at step {}; checkpoint {} (rerun the same command to resume)", o.label, step,
                   summary.last_checkpoint);
      throw core::Interrupted(signal != 0 ? signal : SIGTERM);
    }
    if (bar) {
      char post[96];
      std::snprintf(post, sizeof(post), "loss %.4f", loss);
      bar->update(1, post);
    }
  }
  if (bar) bar->finish();
  summary.seconds = elapsed();
  summary.end_step = step;
  summary.samples_per_second = samples / std::max(1e-9, summary.seconds);
  summary.reached_max_steps = step >= o.max_steps;
  if (dp) summary.comm_share = (dp->comm_seconds() - comm0) / std::max(1e-9, summary.seconds);
  // Final checkpoint unless this exact step is already saved; the other ranks wait until it is on disk.
  if (step != resumed.step || !resume_from) summary.last_checkpoint = save(step);
  if (dp) dp->group().barrier();
  spdlog::info("{}: stopped at step {} (loss {:.4f}, {:.2f} samples/s), checkpoint {}", o.label, step,
               summary.last_loss, summary.samples_per_second, summary.last_checkpoint);
  return summary;
}

WarmStartReport warm_start(torch::nn::Module& module, const std::string& checkpoint_path) {
  core::TensorFile f = core::read_safetensors(checkpoint_path);
  std::map<std::string, at::Tensor> saved;
  const std::string prefix = "model/";
  for (const auto& [k, v] : f.tensors)
    if (k.compare(0, prefix.size(), prefix) == 0) saved[k.substr(prefix.size())] = v;
  if (saved.empty()) throw Error(checkpoint_path + ": no model weights in this file; is it a memoryvam checkpoint?");
  WarmStartReport report;
  auto state = core::module_state(module);
  for (auto& [name, t] : state) {
    auto it = saved.find(name);
    if (it == saved.end()) {
      report.initialised.push_back(name);
      continue;
    }
    core::copy_weight(t, it->second, checkpoint_path, name);  // same shape and dtype, or a named error
    report.loaded.push_back(name);
  }
  for (const auto& [name, t] : saved)
    if (!state.count(name)) report.ignored.push_back(name);
  return report;
}

}  // namespace mvam::train
