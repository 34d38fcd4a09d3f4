#include "memoryvam/eval/pipeline.h"

#include <unistd.h>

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

#include "memoryvam/collect/demonstrations.h"
#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/child_processes.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/eval/eval_config.h"
#include "memoryvam/eval/gate_replay.h"
#include "memoryvam/eval/memory_analysis_tables.h"
#include "memoryvam/eval/report.h"
#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/rollout_result.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/eval/video_prediction.h"
#include "memoryvam/metrics/stop_ratio.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"
#include "memoryvam/train/autoencoder_trainer.h"
#include "memoryvam/train/embed.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/stage2.h"
#include "memoryvam/train/trainer.h"
#include "memoryvam/train/training_data.h"
#include "pipeline_report.h"
#include "pipeline_run_folder.h"

namespace mvam::eval {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace pipeline;

namespace {

const std::vector<std::string> kVariants = {"none", "pathway1", "pathway2", "full"};
const std::vector<std::string> kBackbones = {"unet", "dit"};
// Lanes of a side-by-side run: one per core of the 2-core machine the small preset is sized for.
constexpr int kLanes = 2;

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
// Phases of a lane are recorded with its name, and their skips are quiet: every lane passes the shared phases.
class Phases {
 public:
  Phases(std::string dir, std::string lane) : dir_(std::move(dir)), lane_(std::move(lane)) {}
  bool done(const std::string& name) const {
    for (const auto& p : read_phases(dir_))
      if (p.name == name && p.status == "done") return true;
    return false;
  }
  void run(const std::string& name, const std::function<void()>& body, const std::string& note = "") {
    if (done(name)) {
      spdlog::log(lane_.empty() ? spdlog::level::info : spdlog::level::debug, "phase {}: done in an earlier run, skipped",
                  name);
      return;
    }
    spdlog::info("phase {}: starting", name);
    record_phase(dir_, {name, 0.0, "running", note, lane_, pid_});
    const auto t0 = Clock::now();
    auto seconds = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
    try {
      body();
    } catch (const core::Interrupted&) {
      // SIGINT / SIGTERM: the phase kept what it finished (a trainer its last step); a rerun resumes it.
      record_phase(dir_, {name, seconds(), "interrupted", note, lane_, pid_});
      throw;
    } catch (...) {
      record_phase(dir_, {name, seconds(), "failed", note, lane_, pid_});
      throw;
    }
    const double wall = seconds();
    record_phase(dir_, {name, wall, "done", note, lane_, pid_});
    spdlog::info("phase {}: done in {}", name, format_duration(wall));
  }

 private:
  std::string dir_, lane_;
  int64_t pid_ = static_cast<int64_t>(::getpid());
};

// The config one (backbone, variant) is trained and evaluated with.
core::Config variant_config(const core::Config& base, const std::string& backbone, const std::string& variant) {
  core::Config c = base;
  c.set("run.backbone=" + backbone);
  c.set("run.variant=" + std::string(variant == kNoRecon || variant == kShuffled ? "full" : variant));
  if (variant == kNoRecon) c.set("recon.lambda=0");
  return c;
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

// The executed-frame stop ratio of every episode that completed its task (t* known) and ran at least one step after
// it, as written beside its result file. The post window holds only frames the episode executed: padding an episode
// that the gate ended with its still last frame would make every variant that stops score low by construction.
nlohmann::json episode_stop_ratios(const EvalContext& ctx, const std::vector<metrics::EpisodeResult>& episodes,
                                   const std::vector<at::Tensor>& frames) {
  nlohmann::json stops = nlohmann::json::array();
  for (size_t i = 0; i < episodes.size(); ++i) {
    const int64_t t_star = episodes[i].completion_step;
    if (t_star < 1 || t_star > frames[i].size(0) - 2) continue;
    const auto r = metrics::stop_ratio(frames[i], t_star, ctx.stop);
    stops.push_back({{"seed", episodes[i].seed}, {"ratio", r.ratio}, {"motion_pre", r.motion_pre},
                     {"motion_post", r.motion_post}, {"pre_count", r.pre_count}, {"post_count", r.post_count}});
  }
  return stops;
}

// Closed-loop evaluation of one (backbone, setting): one result file per task with its stop ratios beside it;
// tasks whose result file exists are skipped, so a killed evaluation resumes task by task.
void evaluate_setting(const EvalContext& ctx, const std::string& b, const std::string& v) {
  const std::string dir = fmt::format("{}/eval/{}_{}", ctx.out, b, v);
  core::make_dirs(dir);
  // The shuffled-history control is the full model's weights with recap.shuffle_history turned on at load.
  policy::Policy pol = policy::Policy::load(*train::latest_checkpoint(stage2_dir(ctx.out, b, v)),
                                            v == kShuffled ? std::vector<std::string>{"recap.shuffle_history=true"}
                                                           : std::vector<std::string>{});
  for (const auto& task : ctx.plan.tasks) {
    const std::string path = result_path(ctx.out, b, v, task);
    if (fs::exists(path)) continue;
    RolloutOptions ro;
    ro.episodes = ctx.plan.eval_episodes;
    ro.seed_base = ctx.opts.seed_base;
    ro.num_envs = ctx.opts.num_envs;
    ro.variant = v;
    ro.backbone = b;
    ro.video_dir = dir + "/videos";
    ro.videos = ctx.opts.videos_per_task;
    std::vector<at::Tensor> frames;
    const auto episodes = run_rollouts(pol, task, ro, &frames);
    core::write_file_atomic(stop_ratio_path(path), episode_stop_ratios(ctx, episodes, frames).dump(1));
    write_episodes_json(path, episodes);
  }
}

// The decision-critical frames of the first held-out ×3 demonstration that counted all three placements (each
// placement's return to the plate looks alike; only memory tells them apart) next to the gate's q there, taken from
// `as_recorded`, the replay of every demonstration of `heldout` in file order.
void write_critical_frames(policy::Policy& pol, const std::string& out, const std::vector<std::string>& heldout,
                           const std::vector<metrics::EpisodeResult>& as_recorded, const std::string& b) {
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

// Replays every held-out demonstration through one setting's policy, as recorded and slowed down; for the full
// model, also the decision-critical frames table.
void replay_setting_gate(const std::string& out, const std::vector<std::string>& heldout, const std::string& b,
                         const std::string& v) {
  policy::Policy pol = policy::Policy::load(*train::latest_checkpoint(stage2_dir(out, b, v)));
  std::vector<metrics::EpisodeResult> as_recorded;
  for (int64_t k : {int64_t{1}, kGateReplaySlowdown}) {
    auto eps = replay_gate(pol, heldout, k);
    for (auto& e : eps) {
      e.variant = v;
      e.backbone = b;
    }
    write_episodes_json(gate_replay_path(out, b, v, k), eps);
    if (k == 1) as_recorded = std::move(eps);
  }
  if (v == "full") write_critical_frames(pol, out, heldout, as_recorded, b);
}

// One run of a plan: its config (the plan's overrides applied), folders and phase record, and what its phases hand
// to later ones (dataset files, the autoencoder, the training data loaded once). Not copyable: ctx refers to it.
struct PipelineRun {
  PipelineRun(const core::Config& base, const PipelinePlan& p)
      : plan(p), cfg(with_overrides(base, p)), out(p.out_dir), report_dir(p.out_dir + "/report"),
        phases(report_dir, p.lane), eval_opts(prepare(*this)), ctx{plan, eval_opts, membench_stop_ratio(eval_opts), {}, out},
        ae_path(out + "/autoencoder/autoencoder.safetensors") {
    ctx.win = metrics::stop_windows(ctx.stop);
    settings = plan.variants;
    if (plan.recon_ablation) settings.push_back(kNoRecon);
    if (plan.shuffled_control) settings.push_back(kShuffled);
    need_memory = std::any_of(plan.variants.begin(), plan.variants.end(), [](auto& v) { return v != "none"; });
    none_own_stage1 = plan.equal_compute && need_memory &&
                      std::find(plan.variants.begin(), plan.variants.end(), "none") != plan.variants.end();
  }
  PipelineRun(const PipelineRun&) = delete;
  PipelineRun& operator=(const PipelineRun&) = delete;

  const PipelinePlan& plan;
  /// The config as given with the plan's overrides applied.
  core::Config cfg;
  std::string out, report_dir;
  Phases phases;
  EvalOptions eval_opts;
  EvalContext ctx;
  std::string ae_path;
  /// The plan's variants, then the extra settings it asks for (kNoRecon, kShuffled).
  std::vector<std::string> settings;
  /// Some variant reads the memory, so Stage 1 trains its memory phase.
  bool need_memory = false;
  /// With equal_compute, "none" (and "pathway2") get a longer memoryless Stage 1 of their own (stage1_none_dir).
  bool none_own_stage1 = false;
  /// data/<task>.hdf5 and heldout/<task>.hdf5, filled by the collect phase.
  std::vector<std::string> files, heldout;

  // The training data (latents through the frozen autoencoder, history embeddings), loaded once on first use
  // for every Stage 1 and Stage 2 run: loading takes minutes at the reproduce's 15 tasks.
  const train::TrainingData& training_data() {
    if (!shared_data) shared_data = train::load_training_data(cfg, files, ae_path, /*embeddings=*/true);
    return *shared_data;
  }
  /// Frees the training data (a parent of lanes holds none while they run).
  void release_training_data() { shared_data.reset(); }

 private:
  std::optional<train::TrainingData> shared_data;

  static core::Config with_overrides(const core::Config& base, const PipelinePlan& p) {
    core::Config c = base;
    for (const auto& o : p.overrides) c.set(o);
    return c;
  }
  // Makes the run folder, writes the resolved base config, then reads [eval] (in that order, as a rerun expects).
  static EvalOptions prepare(const PipelineRun& run) {
    core::make_dirs(run.out + "/data");
    core::make_dirs(run.report_dir + "/configs");
    run.cfg.write(run.report_dir + "/configs/00_base.toml");
    return EvalOptions::from(run.cfg);
  }
  // Stop-ratio windows at membench's control rate.
  static metrics::StopRatioOptions membench_stop_ratio(const EvalOptions& o) {
    metrics::StopRatioOptions sr = o.stop_ratio;
    sr.control_hz(sim::kControlHz);
    return sr;
  }
};

// The collection options of a phase: `episodes` demonstrations at the plan's resolution from `seed`.
collect::CollectOptions collect_options(const PipelineRun& run, int64_t episodes, uint64_t seed) {
  collect::CollectOptions co;
  co.episodes = episodes;
  co.seed = seed;
  co.resolution = run.plan.resolution;
  return co;
}

// 1. Demonstrations, one file per task, then the held-out demonstrations for video prediction from seeds of their own.
void collect_phase(PipelineRun& run) {
  auto run_seed = [&] { return static_cast<uint64_t>(run.cfg.get_or<int64_t>("run.seed", 0)); };
  for (const auto& task : run.plan.tasks) {
    const std::string path = fmt::format("{}/data/{}.hdf5", run.out, task);
    run.files.push_back(path);
    run.phases.run("collect/" + task, [&] {
      if (fs::exists(path)) return;
      const auto s =
          collect::collect_demonstrations(task, path, collect_options(run, run.plan.demos_per_task, run_seed()));
      spdlog::info("collect {}: {} demos, expert success {:.0f}%, {:.1f} s", task, s.written,
                   100 * s.expert_success_rate(), s.seconds);
    });
  }
  if (run.plan.heldout_demos == 0) return;
  for (const auto& task : run.plan.tasks) {
    const std::string path = fmt::format("{}/heldout/{}.hdf5", run.out, task);
    run.heldout.push_back(path);
    run.phases.run("collect/heldout/" + task, [&] {
      if (fs::exists(path)) return;
      core::make_dirs(run.out + "/heldout");
      collect::collect_demonstrations(
          task, path, collect_options(run, run.plan.heldout_demos, core::derive_seed(run_seed(), "heldout")));
    });
  }
}

// 2. The frozen image autoencoder.
void autoencoder_phase(PipelineRun& run) {
  run.phases.run("autoencoder",
                 [&] { train::run_autoencoder_training(run.cfg, run.files, run.out + "/autoencoder", {}); });
}

// 3. The embedding caches, one per dataset file.
void embeddings_phase(PipelineRun& run) {
  for (size_t i = 0; i < run.files.size(); ++i)
    run.phases.run("embed/" + run.plan.tasks[i], [&] { train::embed_dataset(run.cfg, run.files[i]); });
}

// 4. The training data's latents through the frozen autoencoder, cached next to each dataset file (the first load
// builds the caches; lanes then read them).
void latents_phase(PipelineRun& run) {
  run.phases.run("latents", [&] { run.training_data(); });
}

// A phase after the shared ones: its name, the phases whose outputs it reads, and its work.
struct LanePhase {
  std::string name;
  std::vector<std::string> after;
  std::function<void()> body;
};

// 5. Stage 1 of one backbone: memoryless warm start, then memory (only the memoryless phase when no variant reads
// the memory).
void add_stage1(PipelineRun& run, const std::string& b, std::vector<LanePhase>& out) {
  out.push_back({"stage1/" + b, {}, [&run, b] {
                   train::run_stage1(variant_config(run.cfg, b, run.need_memory ? "full" : "none"),
                                     run.training_data(), run.ae_path, stage1_dir(run.out, b, false), {});
                 }});
}

// Held-out video prediction of the memoryless phase vs the memory phase (its steps come on top), and Table 3c: the
// stop ratio on the video each one generates after t*.
void add_video_prediction(PipelineRun& run, const std::string& b, std::vector<LanePhase>& out) {
  if (!run.need_memory || run.heldout.empty()) return;
  out.push_back({"video/" + b, {"stage1/" + b}, [&run, b] {
                   const std::string s1 = stage1_dir(run.out, b, false);
                   VideoPredictionOptions vo;
                   vo.windows_per_demo(1).seed(static_cast<uint64_t>(run.cfg.get_or<int64_t>("run.seed", 0)));
                   // stage1.memoryless_steps = 0 leaves no memoryless phase to compare against.
                   std::vector<std::string> ckpts;
                   for (const char* phase : {"/memoryless", "/memory"})
                     if (auto c = train::latest_checkpoint(s1 + phase)) ckpts.push_back(*c);
                   const VideoEvaluation e = compare_video_prediction(ckpts, run.heldout, vo);
                   core::make_dirs(run.report_dir + "/tables");
                   write_table(e.prediction, run.report_dir + "/tables", "09_video_prediction_" + b);
                   if (e.stop_ratio)
                     write_table(*e.stop_ratio, run.report_dir + "/tables", "12_stop_ratio_generated_" + b);
                 }});
}

// The Stage 1 runs beyond the main one: without L_recon (recon_ablation), and the "none" variant's longer
// memoryless run (equal_compute). Both start from the main run's memoryless phase instead of repeating it.
void add_stage1_extras(PipelineRun& run, const std::string& b, std::vector<LanePhase>& out) {
  if (run.plan.recon_ablation)
    out.push_back({"stage1/" + b + "_norecon", {"stage1/" + b}, [&run, b] {
                     // The memoryless phase does not see L_recon: the ablation shares the main run's.
                     seed_run_folder(stage1_dir(run.out, b, false) + "/memoryless",
                                     stage1_dir(run.out, b, true) + "/memoryless");
                     train::run_stage1(variant_config(run.cfg, b, kNoRecon), run.training_data(), run.ae_path,
                                       stage1_dir(run.out, b, true), {});
                   }});
  if (run.none_own_stage1)
    out.push_back({"stage1/" + b + "_none", {"stage1/" + b}, [&run, b] {
                     core::Config nc = variant_config(run.cfg, b, "none");
                     const auto s1 = train::Stage1Options::from(run.cfg);
                     nc.set(fmt::format("stage1.max_steps={}", s1.memoryless_steps + s1.max_steps));
                     seed_run_folder(stage1_dir(run.out, b, false) + "/memoryless",
                                     stage1_none_dir(run.out, b) + "/memoryless");
                     train::run_stage1(nc, run.training_data(), run.ae_path, stage1_none_dir(run.out, b), {});
                   }});
}

// 6. Stage 2 of one backbone, per setting (the shuffled control evaluates the full model's weights); each setting's
// resolved config goes into the report. none and pathway2 start from the memoryless backbone
// (resolve_stage1_checkpoint), the longer one under equal_compute.
void add_stage2(PipelineRun& run, const std::string& b, std::vector<LanePhase>& out) {
  for (const auto& v : run.settings) {
    if (v == kShuffled) continue;
    const bool history_agnostic = v == "none" || v == "pathway2";
    const std::string from = history_agnostic && run.none_own_stage1 ? "stage1/" + b + "_none"
                             : v == kNoRecon                         ? "stage1/" + b + "_norecon"
                                                                     : "stage1/" + b;
    out.push_back({fmt::format("stage2/{}/{}", b, v), {from}, [&run, b, v, history_agnostic] {
                     const core::Config vc = variant_config(run.cfg, b, v);
                     vc.write(fmt::format("{}/configs/{}_{}.toml", run.report_dir, b, v));
                     const std::string s1 = train::resolve_stage1_checkpoint(
                         history_agnostic && run.none_own_stage1 ? stage1_none_dir(run.out, b)
                                                                 : stage1_dir(run.out, b, v == kNoRecon),
                         vc);
                     train::run_stage2(vc, run.training_data(), s1, stage2_dir(run.out, b, v), {});
                   }});
  }
}

// The Stage 2 run a setting's policy comes from (the shuffled control evaluates the full model).
std::string stage2_phase_of(const std::string& b, const std::string& v) {
  return fmt::format("stage2/{}/{}", b, v == kShuffled ? "full" : v);
}

// 7. Closed-loop evaluation of one backbone's settings.
void add_evaluations(PipelineRun& run, const std::string& b, std::vector<LanePhase>& out) {
  for (const auto& v : run.settings)
    out.push_back({fmt::format("eval/{}/{}", b, v), {stage2_phase_of(b, v)},
                   [&run, b, v] { evaluate_setting(run.ctx, b, v); }});
}

// 8. The Cue Gate replayed on the held-out demonstrations (when there are any).
void add_gate_replays(PipelineRun& run, const std::string& b, std::vector<LanePhase>& out) {
  if (run.heldout.empty()) return;
  for (const auto& v : gate_replay_settings(run.settings))
    out.push_back({fmt::format("gate/{}/{}", b, v), {stage2_phase_of(b, v)},
                   [&run, b, v] { replay_setting_gate(run.out, run.heldout, b, v); }});
}

// Everything of one backbone after the shared phases, in the order a lane prefers them: the Stage 1 runs, Stage 2,
// held-out video, evaluation, the gate replay (the long chains first). Each phase comes after those it reads.
std::vector<LanePhase> backbone_phases(PipelineRun& run, const std::string& b) {
  std::vector<LanePhase> out;
  add_stage1(run, b, out);
  add_stage1_extras(run, b, out);
  add_stage2(run, b, out);
  add_video_prediction(run, b, out);
  add_evaluations(run, b, out);
  add_gate_replays(run, b, out);
  return out;
}

// Every backbone's phases, the backbones in plan order.
std::vector<LanePhase> lane_phases(PipelineRun& run) {
  std::vector<LanePhase> all;
  for (const auto& b : run.plan.backbones)
    for (auto& p : backbone_phases(run, b)) all.push_back(std::move(p));
  return all;
}

// One lane (pipeline.h): claims the first phase whose inputs are done, from either backbone, until none is left. A
// phase that fails is logged and recorded, the lane goes on with what does not read from it, and its exit is then an
// error naming it; an interrupt stops the lane at once.
void run_lane(PipelineRun& run) {
  const std::vector<LanePhase> phases = lane_phases(run);
  std::vector<PhaseCandidate> candidates;
  for (const auto& p : phases) candidates.push_back({p.name, p.after});
  std::vector<std::string> failed;
  for (;;) {
    const PhaseClaim c = claim_phase(run.report_dir, candidates, run.plan.lane);
    if (c.name.empty()) {
      if (!c.waiting) break;
      // Another lane is running what the rest reads from.
      for (int i = 0; i < 20 && core::stop_signal() == 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
      if (core::stop_signal() != 0) throw core::Interrupted(core::stop_signal());
      continue;
    }
    const auto& p = *std::find_if(phases.begin(), phases.end(), [&](const LanePhase& q) { return q.name == c.name; });
    try {
      run.phases.run(p.name, p.body);
    } catch (const core::Interrupted&) {
      throw;
    } catch (const std::exception& e) {
      spdlog::error("phase {} failed: {}", p.name, e.what());
      failed.push_back(p.name);
    }
  }
  if (!failed.empty())
    throw Error(fmt::format("{}: phase {} failed (see above)", run.plan.name, fmt::join(failed, ", ")));
}

// The lanes (pipeline.h); returns when all have finished. A phase that fails leaves the lanes running what does not
// read from it: those phases are done when the run is resumed.
void run_lanes(PipelineRun& run) {
  release_phases(run.report_dir);  // no lane of an earlier invocation is running
  std::vector<core::ChildCommand> lanes;
  for (int i = 1; i <= kLanes; ++i) {
    core::ChildCommand c;
    c.argv = run.plan.lane_command;
    c.label = "lane" + std::to_string(i);
    c.argv.insert(c.argv.end(), {"--lane", c.label});
    c.executable = "/proc/self/exe";
    c.env = core::one_compute_thread_env();
    c.prefix_output = true;
    lanes.push_back(std::move(c));
  }
  run.release_training_data();
  spdlog::info("{} lanes side by side, one process with one compute thread each, taking the next phase whose inputs "
               "are done from any backbone (their lines start with [lane<n>])",
               kLanes);
  const core::ChildrenResult r = core::run_children(lanes, {/*stop_others_on_failure=*/false, 0.0});
  if (core::stop_signal() != 0) throw core::Interrupted(core::stop_signal());
  // Name the phases that failed; a lane that failed outside any phase otherwise.
  std::vector<std::string> failed;
  for (const auto& p : read_phases(run.report_dir))
    if (p.status == "failed") failed.push_back("phase " + p.name);
  if (failed.empty())
    for (size_t i = 0; i < lanes.size(); ++i)
      if (r.codes[i] != 0) failed.push_back(fmt::format("lane {} (exit {})", lanes[i].label, r.codes[i]));
  if (!failed.empty())
    throw Error(fmt::format("{}: {} failed (the lines above say why); the other phases are kept: rerun to resume",
                            run.plan.name, fmt::join(failed, ", ")));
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
  p.side_by_side = cfg.get_or<bool>(s + "side_by_side", false);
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
  PipelineRun run(base_cfg, plan);
  collect_phase(run);
  autoencoder_phase(run);
  embeddings_phase(run);
  ReportOutput report;
  if (!plan.lane.empty()) {
    run_lane(run);  // a lane: its parent writes the report
  } else if (plan.side_by_side && !plan.lane_command.empty()) {
    latents_phase(run);
    run_lanes(run);
    report = write_pipeline_report(base_cfg, run.cfg, run.ctx, run.settings);
  } else {
    latents_phase(run);
    // Each backbone is trained, evaluated and reported before the next one starts, so a long run has a readable
    // report for each finished backbone.
    for (const auto& b : plan.backbones) {
      for (const auto& p : backbone_phases(run, b)) run.phases.run(p.name, p.body);
      report = write_pipeline_report(base_cfg, run.cfg, run.ctx, run.settings);
    }
  }

  PipelineResult r;
  r.report_path = report.path;
  r.summary_markdown = to_markdown(report.main_table);
  r.wall_seconds = std::chrono::duration<double>(Clock::now() - t_start).count();
  return r;
}

}  // namespace mvam::eval
