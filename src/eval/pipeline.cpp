#include "memoryvam/eval/pipeline.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <functional>
#include <optional>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/core/system_info.h"
#include "memoryvam/data/embedding_cache.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/eval/completion_timing.h"
#include "memoryvam/eval/demonstrations.h"
#include "memoryvam/eval/eval_config.h"
#include "memoryvam/eval/gate_replay.h"
#include "memoryvam/eval/memory_analysis.h"
#include "memoryvam/eval/plot.h"
#include "memoryvam/eval/report.h"
#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/stop_ratio.h"
#include "memoryvam/eval/success_table.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/eval/video_prediction.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"
#include "memoryvam/train/autoencoder_trainer.h"
#include "memoryvam/train/embed.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/stage2.h"
#include "memoryvam/train/trainer.h"
#include "memoryvam/train/training_data.h"

namespace mvam::eval {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

const std::vector<std::string> kVariants = {"none", "pathway1", "pathway2", "full"};
const std::vector<std::string> kBackbones = {"unet", "dit"};

// Extra evaluation settings beyond the four variants.
constexpr const char* kNoRecon = "full_norecon";
constexpr const char* kShuffled = "full_shuffled";

template <typename T>
std::vector<T> get_list(const core::Config& cfg, const std::string& key, std::vector<T> fallback) {
  return cfg.has(key) ? cfg.get<std::vector<T>>(key) : fallback;
}

void require_in(const std::vector<std::string>& values, const std::vector<std::string>& allowed, const std::string& what) {
  for (const auto& v : values)
    if (std::find(allowed.begin(), allowed.end(), v) == allowed.end())
      throw Error(fmt::format("{}: unknown value '{}' (valid: {})", what, v, fmt::join(allowed, ", ")));
}

// Phase bookkeeping in <report>/phases.json: finished phases are skipped on a rerun.
class Phases {
 public:
  explicit Phases(std::string dir) : dir_(std::move(dir)) {}
  bool done(const std::string& name) const {
    for (const auto& p : read_phases(dir_))
      if (p.name == name && p.status == "done") return true;
    return false;
  }
  void run(const std::string& name, const std::function<void()>& body, const std::string& note = "") {
    if (done(name)) {
      spdlog::info("phase {}: done in an earlier run, skipped", name);
      return;
    }
    spdlog::info("phase {}: starting", name);
    record_phase(dir_, {name, 0.0, "running", note});
    const auto t0 = Clock::now();
    try {
      body();
    } catch (...) {
      record_phase(dir_, {name, std::chrono::duration<double>(Clock::now() - t0).count(), "failed", note});
      throw;
    }
    const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
    record_phase(dir_, {name, wall, "done", note});
    spdlog::info("phase {}: done in {}", name, format_duration(wall));
  }

 private:
  std::string dir_;
};

// The config one (backbone, variant) is trained and evaluated with.
core::Config variant_config(const core::Config& base, const std::string& backbone, const std::string& variant) {
  core::Config c = base;
  c.set("run.backbone=" + backbone);
  c.set("run.variant=" + std::string(variant == kNoRecon || variant == kShuffled ? "full" : variant));
  if (variant == kNoRecon) c.set("recon.lambda=0");
  return c;
}

std::string stage1_dir(const std::string& out, const std::string& backbone, bool norecon) {
  return fmt::format("{}/stage1_{}{}", out, backbone, norecon ? "_norecon" : "");
}

// The memoryless run that continues the shared memoryless phase for as many steps as the memory phase adds, so the
// history-agnostic backbone of "none" and "pathway2" gets the same Stage 1 compute as the memory variants'
// (PipelinePlan::equal_compute).
std::string stage1_none_dir(const std::string& out, const std::string& backbone) {
  return fmt::format("{}/stage1_{}_none", out, backbone);
}

// Copies the newest checkpoint of `from` into the run folder `to` (unless it has one), so a run resumes from it.
void seed_run_folder(const std::string& from, const std::string& to) {
  const auto shared = train::latest_checkpoint(from);
  if (!shared || train::latest_checkpoint(to)) return;
  const fs::path dst = fs::path(to) / "checkpoints" / fs::path(*shared).filename();
  core::make_dirs(dst.parent_path().string());
  fs::copy_file(*shared, dst.string() + ".tmp", fs::copy_options::overwrite_existing);
  fs::rename(dst.string() + ".tmp", dst);
}

std::string stage2_dir(const std::string& out, const std::string& backbone, const std::string& variant) {
  return fmt::format("{}/stage2_{}_{}", out, backbone, variant == kShuffled ? "full" : variant);
}

// Frames [T, H, W, 3] padded with the last frame up to `length` (the robot is idle once its episode ended).
at::Tensor pad_frames(const at::Tensor& frames, int64_t length) {
  if (frames.size(0) >= length) return frames;
  return torch::cat({frames, frames[-1].unsqueeze(0).expand({length - frames.size(0), -1, -1, -1})}, 0);
}

std::string stop_ratio_path(const std::string& result_path) {
  return result_path.substr(0, result_path.size() - 5) + ".stop_ratio.json";
}

// What every evaluation of a pipeline run shares.
struct EvalContext {
  const PipelinePlan& plan;
  const EvalOptions& opts;
  /// Stop-ratio options at membench's control rate, and the windows they give.
  StopRatioOptions stop;
  StopWindows win;
  std::string out;
};

struct ReportOutput {
  std::string path;
  /// The plan's success table (its own tasks, every variant and backbone).
  Table main_table;
};

// Closed-loop evaluation of one (backbone, setting): one result file per task with its stop ratios beside it;
// tasks whose result file exists are skipped, so a killed evaluation resumes task by task.
void evaluate_setting(const EvalContext& ctx, const std::string& b, const std::string& v) {
  const PipelinePlan& plan = ctx.plan;
  const EvalOptions& eval_opts = ctx.opts;
  const StopRatioOptions& sr = ctx.stop;
  const StopWindows& win = ctx.win;
  const std::string& out = ctx.out;
  const std::string dir = fmt::format("{}/eval/{}_{}", out, b, v);
  core::make_dirs(dir);
  // The shuffled-history control is the full model's weights with recap.shuffle_history turned on at load.
  policy::Policy pol = policy::Policy::load(*train::latest_checkpoint(stage2_dir(out, b, v)),
                                            v == kShuffled ? std::vector<std::string>{"recap.shuffle_history=true"}
                                                           : std::vector<std::string>{});
  for (const auto& task : plan.tasks) {
    const std::string path = fmt::format("{}/{}.json", dir, task);
    if (fs::exists(path)) continue;
    RolloutOptions ro;
    ro.episodes = plan.eval_episodes;
    ro.seed_base = eval_opts.seed_base;
    ro.num_envs = eval_opts.num_envs;
    ro.variant = v;
    ro.backbone = b;
    ro.video_dir = dir + "/videos";
    ro.videos = eval_opts.videos_per_task;
    std::vector<at::Tensor> frames;
    const auto episodes = run_rollouts(pol, task, ro, &frames);
    // Stop ratio of every episode that completed its task (t* known).
    nlohmann::json stops = nlohmann::json::array();
    for (size_t i = 0; i < episodes.size(); ++i) {
      const int64_t t_star = episodes[i].completion_step;
      if (t_star < 1) continue;
      const auto r = stop_ratio(pad_frames(frames[i], t_star + win.post + 1), t_star, sr);
      stops.push_back({{"seed", episodes[i].seed}, {"ratio", r.ratio}, {"motion_pre", r.motion_pre},
                       {"motion_post", r.motion_post}, {"pre_count", r.pre_count}, {"post_count", r.post_count}});
    }
    core::write_file_atomic(stop_ratio_path(path), stops.dump(1));
    write_episodes_json(path, episodes);
  }
}

// The settings whose Cue Gate is replayed on the held-out demonstrations: the full model and its ablation (Table 3b).
std::vector<std::string> gate_replay_settings(const std::vector<std::string>& settings) {
  std::vector<std::string> out;
  for (const auto& v : settings)
    if (v == "full" || v == kNoRecon) out.push_back(v);
  return out;
}

std::string gate_replay_path(const std::string& out, const std::string& b, const std::string& v, int64_t repeat) {
  return fmt::format("{}/eval/{}_{}/gate_replay_x{}.json", out, b, v, repeat);
}

// The slowed replay shows every frame twice (see gate_replay.h).
constexpr int64_t kGateReplaySlowdown = 2;

// Replays every held-out demonstration through one setting's policy, as recorded and slowed down. For the full
// model, also the decision-critical frames of the first held-out ×3 demonstration (each placement's return to the
// plate looks alike; only memory tells them apart) next to the gate's q there.
void replay_setting_gate(const std::string& out, const std::vector<std::string>& heldout, const std::string& b,
                         const std::string& v) {
  policy::Policy pol = policy::Policy::load(*train::latest_checkpoint(stage2_dir(out, b, v)));
  std::vector<EpisodeResult> as_recorded;
  for (int64_t k : {int64_t{1}, kGateReplaySlowdown}) {
    auto eps = replay_gate(pol, heldout, k);
    for (auto& e : eps) {
      e.variant = v;
      e.backbone = b;
    }
    write_episodes_json(gate_replay_path(out, b, v, k), eps);
    if (k == 1) as_recorded = std::move(eps);
  }
  if (v != "full") return;
  // The first ×3 demonstration that counted all three placements; its q from the replay above (file order).
  size_t offset = 0;
  for (const auto& path : heldout) {
    const auto demos = data::read_dataset(path);
    for (size_t i = 0; i < demos.size(); ++i) {
      const auto steps = demo_subgoal_steps(demos[i]);
      if (demos[i].task.find("x3") == std::string::npos || steps.size() < 3) continue;
      std::vector<std::string> labels;
      for (size_t j = 0; j < steps.size(); ++j) labels.push_back(fmt::format("subgoal {}/{}", j + 1, steps.size()));
      Table t = critical_frame_table(demo_frame_embeddings(pol, demos[i]), as_recorded.at(offset + i).gate_trace,
                                     steps, labels);
      t.title = fmt::format("Decision-critical frames of a held-out {} demonstration (seed {}, {} full): frame "
                            "similarity vs the gate's q",
                            demos[i].task, demos[i].seed, b);
      write_table(t, out + "/report/tables", "11_critical_frames_" + b);
      return;
    }
    offset += demos.size();
  }
}

// Tables, plots, report_meta.json and report.md from every result file present.
ReportOutput write_pipeline_report(const core::Config& base_cfg, const core::Config& cfg, const EvalContext& ctx,
                                   const std::vector<std::string>& settings) {
  const PipelinePlan& plan = ctx.plan;
  const EvalOptions& eval_opts = ctx.opts;
  const StopRatioOptions& sr = ctx.stop;
  const StopWindows& win = ctx.win;
  const std::string& out = ctx.out;
  const std::string report_dir = out + "/report";
  std::vector<EpisodeResult> all;
  std::map<std::string, std::vector<EpisodeResult>> by_setting;
  std::map<std::string, std::vector<StopRatioResult>> stops_by_setting;
  for (const auto& b : plan.backbones)
    for (const auto& v : settings)
      for (const auto& task : plan.tasks) {
        const std::string path = fmt::format("{}/eval/{}_{}/{}.json", out, b, v, task);
        if (!fs::exists(path)) continue;
        auto eps = read_episodes(path);
        auto& dst = by_setting[b + "/" + v];
        dst.insert(dst.end(), eps.begin(), eps.end());
        all.insert(all.end(), eps.begin(), eps.end());
        for (const auto& j : nlohmann::json::parse(core::read_file(stop_ratio_path(path)))) {
          StopRatioResult r;
          r.ratio = j["ratio"];
          r.motion_pre = j["motion_pre"];
          r.motion_post = j["motion_post"];
          r.pre_count = j["pre_count"];
          r.post_count = j["post_count"];
          stops_by_setting[b + "/" + v].push_back(r);
        }
      }
  const std::string tables = report_dir + "/tables", plots = report_dir + "/plots";
  core::make_dirs(tables);
  core::make_dirs(plots);
  const auto summaries = summarize(all);
  const TableLayout plan_layout{plan.name + " tasks", plan.tasks, plan.tasks};
  const Table main_table = success_table(summaries, plan_layout, SuccessMetric::kSuccessRate);
  write_table(main_table, tables, "01_success");
  write_table(success_table(summaries, plan_layout,
                            SuccessMetric::kTieredSuccess),
              tables, "02_tiered_success");
  write_table(success_table(summaries, table1_layout(cfg), SuccessMetric::kSuccessRate), tables, "03_table1_success");
  write_table(success_table(summaries, table2_layout(cfg), SuccessMetric::kSuccessRate), tables, "04_table2_success");
  write_table(task_detail_table(summaries), tables, "05_task_detail");
  for (const auto& b : plan.backbones) {
    // Table 3b: gate timing with and without the reconstruction loss (the full model alone when not ablated).
    std::vector<std::pair<std::string, std::vector<EpisodeResult>>> timing;
    if (by_setting.count(b + "/full")) timing.emplace_back("with L_recon", by_setting[b + "/full"]);
    if (by_setting.count(b + "/" + kNoRecon)) timing.emplace_back("without L_recon", by_setting[b + "/" + kNoRecon]);
    if (!timing.empty())
      write_table(completion_timing_table(timing, eval_opts.timing_thresholds), tables, "06_completion_timing_" + b);
    // Table 3c: stop ratio with and without memory.
    std::vector<std::pair<std::string, std::vector<StopRatioResult>>> stop;
    for (const auto& v : settings)
      if (stops_by_setting.count(b + "/" + v)) stop.emplace_back(v, stops_by_setting[b + "/" + v]);
    if (!stop.empty()) write_table(stop_ratio_table(stop, sr), tables, "07_stop_ratio_" + b);
    if (plan.shuffled_control && by_setting.count(b + "/" + kShuffled))
      write_table(shuffled_memory_table(summaries, "full", kShuffled, b, plan.tasks), tables, "08_shuffled_memory_" + b);
    // The gate on held-out expert demonstrations, as recorded and slowed down (gate_replay.h).
    std::vector<std::pair<std::string, std::vector<EpisodeResult>>> replay;
    for (const auto& v : gate_replay_settings(settings))
      for (int64_t k : {int64_t{1}, kGateReplaySlowdown}) {
        const std::string path = gate_replay_path(out, b, v, k);
        if (fs::exists(path))
          replay.emplace_back(k == 1 ? v : fmt::format("{}, {}x slower", v, k), read_episodes(path));
      }
    if (!replay.empty()) {
      Table t = completion_timing_table(replay, eval_opts.timing_thresholds,
                                        "Cue Gate on held-out expert demonstrations (replayed; the policy does not act)");
      t.notes.push_back(fmt::format("{0}x slower: every frame shown {0} times, t* scaled with it; a gate that reads the "
                                    "task state fires near the scaled t* (Δ ≈ 0), one that counts elapsed time fires "
                                    "at the original t* (Δ ≈ −(1 − 1/{0}) × the row's mean t*)",
                                    kGateReplaySlowdown));
      write_table(t, tables, "10_gate_replay_" + b);
      // q over one counting-task demonstration, as recorded and slowed down.
      LinePlot p;
      for (const auto& [label, eps] : replay) {
        if (label.rfind("full", 0) != 0 || label.find(kNoRecon) != std::string::npos) continue;
        auto it = std::find_if(eps.begin(), eps.end(), [](const EpisodeResult& e) {
          return e.task.find("x3") != std::string::npos && e.completion_step >= 0;
        });
        if (it == eps.end()) continue;
        LineSeries ls{label, {}, it->gate_trace};
        for (size_t t = 0; t < ls.y.size(); ++t) ls.x.push_back(static_cast<double>(t));
        p.series.push_back(ls);
        p.vlines.push_back(static_cast<double>(it->completion_step));
        p.title = fmt::format("Cue Gate q on a held-out {} demonstration (seed {})", it->task,
                              static_cast<uint64_t>(it->seed));  // demo seeds are derived 64-bit values
      }
      if (!p.series.empty()) {
        p.x_label = "control step";
        p.y_label = "q";
        p.hlines.push_back({base_cfg.get_or<double>("cue_gate.tau", 0.5), "tau"});
        p.y_min = 0.0;
        p.y_max = 1.0;
        write_line_plot(p, fmt::format("{}/03_gate_replay_{}.png", plots, b));
      }
    }
  }

  // Plots: the Cue Gate over one episode of a counting task, and the average success per setting.
  for (const auto& [key, eps] : by_setting) {
    if (key.find("/full") == std::string::npos || key.find('_') != std::string::npos) continue;
    auto it = std::find_if(eps.begin(), eps.end(), [](const EpisodeResult& e) {
      return e.task.find("x3") != std::string::npos && !e.gate_trace.empty();
    });
    if (it == eps.end()) continue;
    LinePlot p;
    p.title = fmt::format("Cue Gate q over an episode ({}, seed {})", it->task, it->seed);
    p.x_label = "control step";
    p.y_label = "q";
    LineSeries s{"q", {}, it->gate_trace};
    for (size_t t = 0; t < s.y.size(); ++t) s.x.push_back(static_cast<double>(t));
    p.series.push_back(s);
    p.hlines.push_back({base_cfg.get_or<double>("cue_gate.tau", 0.5), "tau"});
    if (it->completion_step >= 0) p.vlines.push_back(static_cast<double>(it->completion_step));
    p.y_min = 0.0;
    p.y_max = 1.0;
    write_line_plot(p, fmt::format("{}/01_gate_{}.png", plots, key.substr(0, key.find('/'))));
  }
  BarChart bars;
  bars.title = "average success rate per setting (%)";
  bars.y_label = "success %";
  for (const auto& [key, eps] : by_setting) {
    double ok = 0;
    for (const auto& e : eps) ok += e.success ? 1 : 0;
    bars.labels.push_back(key);
    bars.values.push_back(eps.empty() ? 0.0 : 100.0 * ok / static_cast<double>(eps.size()));
  }
  bars.y_max = 100.0;
  if (!bars.labels.empty()) write_bar_chart(bars, plots + "/02_success_by_setting.png");

  // Report metadata, then report.md.
  const auto sys = core::system_info();
  nlohmann::json meta;
  meta["title"] = "memoryvam " + plan.name;
  meta["command"] = "memoryvam " + plan.name + " --preset " + base_cfg.name();
  meta["machine"] = fmt::format("{} hardware threads, libtorch {}, BLAS {}", std::thread::hardware_concurrency(),
                                sys.torch_version, sys.blas.vendor);
  meta["notes"] = {
      fmt::format("{} demonstrations per task at {}x{}, {} evaluation episodes per task and setting (seeds from {}).",
                  plan.demos_per_task, plan.resolution, plan.resolution, plan.eval_episodes, eval_opts.seed_base),
      fmt::format("membench runs at {} Hz; stop-ratio windows rescaled from the paper's 20 Hz to w_pre = {}, w_post = {} "
                  "frames; frames after an episode ended repeat its last frame (the robot is idle).",
                  sim::kControlHz, win.pre, win.post),
      // The paper's headline figures (abstract), for comparison with the tables below.
      "The paper's figures: LIBERO-Mem average success 5 % without memory and 42.5 % with MemoryVAM; on real robots "
      "78.3 % on counting (toy pickup), 80.0 % on spatial recall (place and return) and 75.0 % on sequential tracking "
      "(shell game)."};
  core::write_file_atomic(report_dir + "/report_meta.json", meta.dump(2));
  return {write_report(report_dir), main_table};
}

}  // namespace

PipelinePlan PipelinePlan::from(const core::Config& cfg, const std::string& section) {
  if (section != "reproduce" && section != "demo")
    throw Error("pipeline: unknown plan '" + section + "' (use reproduce or demo)");
  const std::string s = section + ".";
  PipelinePlan p;
  p.name = section;
  p.out_dir = cfg.get_or<std::string>(s + "out_dir", "runs/" + section);
  p.tasks = get_list<std::string>(cfg, s + "tasks", sim::task_names());
  p.variants = get_list<std::string>(cfg, s + "variants", kVariants);
  p.backbones = get_list<std::string>(cfg, s + "backbones", kBackbones);
  p.demos_per_task = cfg.get_or<int64_t>(s + "demos_per_task", p.demos_per_task);
  p.resolution = static_cast<int>(cfg.get_or<int64_t>(s + "resolution", p.resolution));
  p.eval_episodes = cfg.get_or<int64_t>(s + "eval_episodes", p.eval_episodes);
  p.recon_ablation = cfg.get_or<bool>(s + "recon_ablation", false);
  p.shuffled_control = cfg.get_or<bool>(s + "shuffled_control", false);
  p.heldout_demos = cfg.get_or<int64_t>(s + "heldout_demos", 0);
  p.equal_compute = cfg.get_or<bool>(s + "equal_compute", false);
  p.overrides = get_list<std::string>(cfg, s + "overrides", {});
  // Validate the names up front so a typo fails before hours of training.
  for (const auto& t : p.tasks) sim::find_task(t);
  require_in(p.variants, kVariants, section + ".variants");
  require_in(p.backbones, kBackbones, section + ".backbones");
  if (p.tasks.empty() || p.variants.empty() || p.backbones.empty())
    throw Error(section + ": tasks, variants and backbones must not be empty");
  if (p.demos_per_task < 1 || p.eval_episodes < 1 || p.heldout_demos < 0)
    throw Error(section + ": demos_per_task and eval_episodes must be >= 1 and heldout_demos >= 0");
  if ((p.recon_ablation || p.shuffled_control) &&
      std::find(p.variants.begin(), p.variants.end(), "full") == p.variants.end())
    throw Error(section + ": recon_ablation and shuffled_control need the 'full' variant");
  return p;
}

PipelineResult run_pipeline(const core::Config& base_cfg, const PipelinePlan& plan) {
  const auto t_start = Clock::now();
  core::Config cfg = base_cfg;
  for (const auto& o : plan.overrides) cfg.set(o);
  const std::string out = plan.out_dir, report_dir = out + "/report";
  core::make_dirs(out + "/data");
  core::make_dirs(report_dir + "/configs");
  cfg.write(report_dir + "/configs/00_base.toml");
  Phases phases(report_dir);
  const EvalOptions eval_opts = EvalOptions::from(cfg);

  // 1. Demonstrations, one file per task.
  std::vector<std::string> files;
  for (const auto& task : plan.tasks) {
    const std::string path = fmt::format("{}/data/{}.hdf5", out, task);
    files.push_back(path);
    phases.run("collect/" + task, [&] {
      if (fs::exists(path)) return;
      CollectOptions co;
      co.episodes = plan.demos_per_task;
      co.seed = static_cast<uint64_t>(cfg.get_or<int64_t>("run.seed", 0));
      co.resolution = plan.resolution;
      const auto s = collect_demonstrations(task, path, co);
      spdlog::info("collect {}: {} demos, expert success {:.0f}%, {:.1f} s", task, s.written,
                   100 * s.expert_success_rate(), s.seconds);
    });
  }

  // Held-out demonstrations for video prediction, from seeds of their own.
  std::vector<std::string> heldout;
  for (const auto& task : plan.tasks) {
    if (plan.heldout_demos == 0) break;
    const std::string path = fmt::format("{}/heldout/{}.hdf5", out, task);
    heldout.push_back(path);
    phases.run("collect/heldout/" + task, [&] {
      if (fs::exists(path)) return;
      core::make_dirs(out + "/heldout");
      CollectOptions co;
      co.episodes = plan.heldout_demos;
      co.seed = core::derive_seed(static_cast<uint64_t>(cfg.get_or<int64_t>("run.seed", 0)), "heldout");
      co.resolution = plan.resolution;
      collect_demonstrations(task, path, co);
    });
  }

  // 2. The frozen image autoencoder, then 3. the embedding caches.
  const std::string ae_path = out + "/autoencoder/autoencoder.safetensors";
  phases.run("autoencoder", [&] { train::run_autoencoder_training(cfg, files, out + "/autoencoder", {}); });
  for (size_t i = 0; i < files.size(); ++i)
    phases.run("embed/" + plan.tasks[i], [&] { train::embed_dataset(cfg, files[i]); });

  // The training data (latents through the frozen autoencoder, history embeddings), loaded once on first use
  // for every Stage 1 and Stage 2 run below: loading takes minutes at the reproduce's 15 tasks.
  std::optional<train::TrainingData> shared_data;
  auto training_data = [&]() -> const train::TrainingData& {
    if (!shared_data) shared_data = train::load_training_data(cfg, files, ae_path, /*embeddings=*/true);
    return *shared_data;
  };

  // What every evaluation shares: stop-ratio windows at membench's control rate; the settings beyond the variants.
  StopRatioOptions sr = eval_opts.stop_ratio;
  sr.control_hz(sim::kControlHz);
  const EvalContext ctx{plan, eval_opts, sr, stop_windows(sr), out};
  ReportOutput report;
  std::vector<std::string> settings = plan.variants;
  if (plan.recon_ablation) settings.push_back(kNoRecon);
  if (plan.shuffled_control) settings.push_back(kShuffled);
  // 4. Stage 1 per backbone (memoryless warm start, then memory); 5. Stage 2 per variant.
  for (const auto& b : plan.backbones) {
    const bool need_memory = std::any_of(plan.variants.begin(), plan.variants.end(), [](auto& v) { return v != "none"; });
    phases.run("stage1/" + b, [&] {
      train::run_stage1(variant_config(cfg, b, need_memory ? "full" : "none"), training_data(), ae_path,
                        stage1_dir(out, b, false), {});
    });
    // Held-out video prediction of the memoryless phase vs the memory phase (its steps come on top).
    if (need_memory && !heldout.empty())
      phases.run("video/" + b, [&] {
        const std::string s1 = stage1_dir(out, b, false);
        VideoPredictionOptions vo;
        vo.windows_per_demo(1).seed(static_cast<uint64_t>(cfg.get_or<int64_t>("run.seed", 0)));
        // stage1.memoryless_steps = 0 leaves no memoryless phase to compare against.
        std::vector<std::string> ckpts;
        for (const char* phase : {"/memoryless", "/memory"})
          if (auto c = train::latest_checkpoint(s1 + phase)) ckpts.push_back(*c);
        const Table t = compare_video_prediction(ckpts, heldout, vo);
        core::make_dirs(report_dir + "/tables");
        write_table(t, report_dir + "/tables", "09_video_prediction_" + b);
      });
    if (plan.recon_ablation)
      phases.run("stage1/" + b + "_norecon", [&] {
        // The memoryless phase does not see L_recon: the ablation shares the main run's instead of repeating it.
        seed_run_folder(stage1_dir(out, b, false) + "/memoryless", stage1_dir(out, b, true) + "/memoryless");
        train::run_stage1(variant_config(cfg, b, kNoRecon), training_data(), ae_path, stage1_dir(out, b, true), {});
      });
    const bool none_own_stage1 = plan.equal_compute && need_memory &&
                                 std::find(plan.variants.begin(), plan.variants.end(), "none") != plan.variants.end();
    if (none_own_stage1)
      phases.run("stage1/" + b + "_none", [&] {
        core::Config nc = variant_config(cfg, b, "none");
        const auto s1 = train::Stage1Options::from(cfg);
        nc.set(fmt::format("stage1.max_steps={}", s1.memoryless_steps + s1.max_steps));
        seed_run_folder(stage1_dir(out, b, false) + "/memoryless", stage1_none_dir(out, b) + "/memoryless");
        train::run_stage1(nc, training_data(), ae_path, stage1_none_dir(out, b), {});
      });
    for (const auto& v : settings) {
      if (v == kShuffled) continue;  // evaluates the full model's weights
      const core::Config vc = variant_config(cfg, b, v);
      vc.write(fmt::format("{}/configs/{}_{}.toml", report_dir, b, v));
      phases.run(fmt::format("stage2/{}/{}", b, v), [&] {
        // none and pathway2 start from the memoryless backbone (resolve_stage1_checkpoint), the longer one under
        // equal_compute.
        const bool history_agnostic = v == "none" || v == "pathway2";
        const std::string s1 = train::resolve_stage1_checkpoint(
            history_agnostic && none_own_stage1 ? stage1_none_dir(out, b) : stage1_dir(out, b, v == kNoRecon), vc);
        train::run_stage2(vc, training_data(), s1, stage2_dir(out, b, v), {});
      });
    }
    // 6. Closed-loop evaluation of this backbone as soon as it is trained, then 7. the report of everything so far,
    // so a long run has a readable report for each finished backbone.
    for (const auto& v : settings)
      phases.run(fmt::format("eval/{}/{}", b, v), [&] { evaluate_setting(ctx, b, v); });
    if (!heldout.empty())
      for (const auto& v : gate_replay_settings(settings))
        phases.run(fmt::format("gate/{}/{}", b, v), [&] { replay_setting_gate(out, heldout, b, v); });
    report = write_pipeline_report(base_cfg, cfg, ctx, settings);
  }

  PipelineResult r;
  r.report_path = report.path;
  r.summary_markdown = to_markdown(report.main_table);
  r.wall_seconds = std::chrono::duration<double>(Clock::now() - t_start).count();
  return r;
}

}  // namespace mvam::eval
