#include "pipeline_report.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <thread>
#include <utility>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/system_info.h"
#include "memoryvam/eval/choice_table.h"
#include "memoryvam/eval/completion_timing_table.h"
#include "memoryvam/eval/memory_analysis_tables.h"
#include "memoryvam/eval/plot.h"
#include "memoryvam/eval/report.h"
#include "memoryvam/eval/rollout_result.h"
#include "memoryvam/eval/stop_ratio_table.h"
#include "memoryvam/eval/success_table.h"
#include "memoryvam/sim/task.h"

namespace mvam::eval::pipeline {

namespace fs = std::filesystem;
using metrics::EpisodeResult;
using metrics::StopRatioResult;

namespace {

using Episodes = std::vector<EpisodeResult>;
// Rows of a completion-timing table: a label and its episodes.
using LabelledEpisodes = std::vector<std::pair<std::string, Episodes>>;

// Every result file present, keyed "<backbone>/<setting>", with the stop ratios written beside each.
struct EvalResults {
  Episodes all;
  std::map<std::string, Episodes> by_setting;
  std::map<std::string, std::vector<StopRatioResult>> stops_by_setting;
};

// The stop ratios evaluate_setting wrote beside a result file.
std::vector<StopRatioResult> read_stop_ratios(const std::string& result_path) {
  std::vector<StopRatioResult> out;
  for (const auto& j : nlohmann::json::parse(core::read_file(stop_ratio_path(result_path)))) {
    StopRatioResult r;
    r.ratio = j["ratio"];
    r.motion_pre = j["motion_pre"];
    r.motion_post = j["motion_post"];
    r.pre_count = j["pre_count"];
    r.post_count = j["post_count"];
    out.push_back(r);
  }
  return out;
}

EvalResults read_results(const EvalContext& ctx, const std::vector<std::string>& settings) {
  EvalResults r;
  for (const auto& b : ctx.plan.backbones)
    for (const auto& v : settings)
      for (const auto& task : ctx.plan.tasks) {
        const std::string path = result_path(ctx.out, b, v, task);
        if (!fs::exists(path)) continue;
        const auto eps = read_episodes(path);
        auto& dst = r.by_setting[b + "/" + v];
        dst.insert(dst.end(), eps.begin(), eps.end());
        r.all.insert(r.all.end(), eps.begin(), eps.end());
        // A setting enters stops_by_setting with its first stop ratio (Table 3c lists settings that have one).
        for (const auto& s : read_stop_ratios(path)) r.stops_by_setting[b + "/" + v].push_back(s);
      }
  return r;
}

// Tables 01-05: success and tiered success on the plan's tasks, the paper's Tables 1 and 2, per-task detail.
// Returns the first, the run's main table.
Table write_success_tables(const std::vector<TaskSummary>& summaries, const PipelinePlan& plan,
                           const core::Config& cfg, const std::string& tables) {
  const TableLayout plan_layout{plan.name + " tasks", plan.tasks, plan.tasks};
  const Table main_table = success_table(summaries, plan_layout, SuccessMetric::kSuccessRate);
  write_table(main_table, tables, "01_success");
  write_table(success_table(summaries, plan_layout, SuccessMetric::kTieredSuccess), tables, "02_tiered_success");
  write_table(success_table(summaries, table1_layout(cfg), SuccessMetric::kSuccessRate), tables, "03_table1_success");
  write_table(success_table(summaries, table2_layout(cfg), SuccessMetric::kSuccessRate), tables, "04_table2_success");
  write_table(task_detail_table(summaries), tables, "05_task_detail");
  return main_table;
}

// Table 3b (06): gate timing with and without the reconstruction loss (the full model alone when not ablated).
void write_timing_table(const EvalResults& r, const EvalContext& ctx, const std::string& b,
                        const std::string& tables) {
  LabelledEpisodes timing;
  if (r.by_setting.count(b + "/full")) timing.emplace_back("with L_recon", r.by_setting.at(b + "/full"));
  if (r.by_setting.count(b + "/" + kNoRecon))
    timing.emplace_back("without L_recon", r.by_setting.at(b + "/" + kNoRecon));
  if (!timing.empty())
    write_table(completion_timing_table(timing, ctx.opts.timing_thresholds), tables, "06_completion_timing_" + b);
}

// The executed-frame stop ratio (07) with and without memory; Table 3c itself, on generated video, is the video
// phase's table 10.
void write_stop_table(const EvalResults& r, const EvalContext& ctx, const std::vector<std::string>& settings,
                      const std::string& b, const std::string& tables) {
  std::vector<std::pair<std::string, std::vector<StopRatioResult>>> stop;
  for (const auto& v : settings)
    if (r.stops_by_setting.count(b + "/" + v)) stop.emplace_back(v, r.stops_by_setting.at(b + "/" + v));
  if (!stop.empty()) write_table(stop_ratio_table(stop, ctx.stop, kExecutedStopRatioTitle), tables, "07_stop_ratio_executed_" + b);
}

// The shuffled-memory control (08), when it was evaluated.
void write_shuffled_table(const EvalResults& r, const std::vector<TaskSummary>& summaries, const EvalContext& ctx,
                          const std::string& b, const std::string& tables) {
  if (ctx.plan.shuffled_control && r.by_setting.count(b + "/" + kShuffled))
    write_table(shuffled_memory_table(summaries, "full", kShuffled, b, ctx.plan.tasks), tables,
                "08_shuffled_memory_" + b);
}

// The gate replays of one backbone that exist, as recorded and slowed down (gate_replay.h).
LabelledEpisodes read_gate_replays(const EvalContext& ctx, const std::vector<std::string>& settings,
                                   const std::string& b) {
  LabelledEpisodes replay;
  for (const auto& v : gate_replay_settings(settings))
    for (int64_t k : {int64_t{1}, kGateReplaySlowdown}) {
      const std::string path = gate_replay_path(ctx.out, b, v, k);
      if (fs::exists(path)) replay.emplace_back(k == 1 ? v : fmt::format("{}, {}x slower", v, k), read_episodes(path));
    }
  return replay;
}

// Table 10: the gate on held-out expert demonstrations, as recorded and slowed down.
void write_gate_replay_table(const LabelledEpisodes& replay, const EvalContext& ctx, const std::string& b,
                             const std::string& tables) {
  Table t = completion_timing_table(replay, ctx.opts.timing_thresholds,
                                    "Cue Gate on held-out expert demonstrations (replayed; the policy does not act)");
  t.notes.push_back(fmt::format("{0}x slower: every frame shown {0} times, t* scaled with it; a gate that reads the "
                                "task state fires near the scaled t* (Δ ≈ 0), one that counts elapsed time fires "
                                "at the original t* (Δ ≈ −(1 − 1/{0}) × the row's mean t*)",
                                kGateReplaySlowdown));
  write_table(t, tables, "10_gate_replay_" + b);
}

// Plot 03: q over one counting-task demonstration, as recorded and slowed down (the full model only).
void write_gate_replay_plot(const LabelledEpisodes& replay, double tau, const std::string& b,
                            const std::string& plots) {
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
  if (p.series.empty()) return;
  p.x_label = "control step";
  p.y_label = "q";
  p.hlines.push_back({tau, "tau"});
  p.y_min = 0.0;
  p.y_max = 1.0;
  write_line_plot(p, fmt::format("{}/03_gate_replay_{}.png", plots, b));
}

// Plot 01: the Cue Gate over one episode of a counting task, per backbone's full model.
void write_gate_plots(const EvalResults& r, double tau, const std::string& plots) {
  for (const auto& [key, eps] : r.by_setting) {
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
    p.hlines.push_back({tau, "tau"});
    if (it->completion_step >= 0) p.vlines.push_back(static_cast<double>(it->completion_step));
    p.y_min = 0.0;
    p.y_max = 1.0;
    write_line_plot(p, fmt::format("{}/01_gate_{}.png", plots, key.substr(0, key.find('/'))));
  }
}

// Plot 02: the average success per setting.
void write_success_bars(const EvalResults& r, const std::string& plots) {
  BarChart bars;
  bars.title = "average success rate per setting (%)";
  bars.y_label = "success %";
  for (const auto& [key, eps] : r.by_setting) {
    double ok = 0;
    for (const auto& e : eps) ok += e.success ? 1 : 0;
    bars.labels.push_back(key);
    bars.values.push_back(eps.empty() ? 0.0 : 100.0 * ok / static_cast<double>(eps.size()));
  }
  bars.y_max = 100.0;
  if (!bars.labels.empty()) write_bar_chart(bars, plots + "/02_success_by_setting.png");
}

// The invocation as a shell command a reader can rerun: argv[0] as "memoryvam", arguments quoted where the shell
// would split or expand them (the --set values of a plan are the usual case).
std::string shell_command(const std::vector<std::string>& argv) {
  std::string out = "memoryvam";
  for (size_t i = 1; i < argv.size(); ++i) {
    const std::string& a = argv[i];
    const bool plain = !a.empty() && a.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                                         "0123456789_./=:,+-@%") == std::string::npos;
    std::string q;
    for (char c : a) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
    out += plain ? " " + a : " '" + q + "'";
  }
  return out;
}

// report_meta.json: title, command, machine and the notes report.md opens with.
void write_report_meta(const core::Config& base_cfg, const EvalContext& ctx, const std::string& report_dir) {
  const PipelinePlan& plan = ctx.plan;
  const auto sys = core::system_info();
  nlohmann::json meta;
  meta["title"] = "memoryvam " + plan.name;
  // The command line as given (its --set flags are the plan); a plan built without one names its preset.
  meta["command"] = plan.lane_command.empty() ? "memoryvam " + plan.name + " --preset " + base_cfg.name()
                                              : shell_command(plan.lane_command);
  meta["machine"] = fmt::format("{} hardware threads, libtorch {}, BLAS {}", std::thread::hardware_concurrency(),
                                sys.torch_version, sys.blas.vendor);
  meta["notes"] = {
      fmt::format("{} demonstrations per task at {}x{}, {} evaluation episodes per task and setting (seeds from {}).",
                  plan.demos_per_task, plan.resolution, plan.resolution, plan.eval_episodes, ctx.opts.seed_base),
      fmt::format("membench runs at {} Hz; the paper's stop-ratio windows (48 / 72 frames, read at LIBERO-Mem's 20 Hz: "
                  "the paper states no rate) rescaled to w_pre = {}, w_post = {} frames; Table 3c is on generated "
                  "video (table 12), the executed-frame ratio (table 07) counts only the frames an episode ran.",
                  sim::kControlHz, ctx.win.pre, ctx.win.post),
      // The paper's headline figures (abstract), for comparison with the tables below.
      "The paper's figures: LIBERO-Mem average success 5 % without memory and 42.5 % with MemoryVAM; on real robots "
      "78.3 % on counting (toy pickup), 80.0 % on spatial recall (place and return) and 75.0 % on sequential tracking "
      "(shell game)."};
  core::write_file_atomic(report_dir + "/report_meta.json", meta.dump(2));
}

}  // namespace

ReportOutput write_pipeline_report(const core::Config& base_cfg, const core::Config& cfg, const EvalContext& ctx,
                                   const std::vector<std::string>& settings) {
  const std::string report_dir = ctx.out + "/report";
  const std::string tables = report_dir + "/tables", plots = report_dir + "/plots";
  const EvalResults results = read_results(ctx, settings);
  core::make_dirs(tables);
  core::make_dirs(plots);
  const double tau = base_cfg.get_or<double>("cue_gate.tau", 0.5);

  // Tables: success over everything, then per backbone timing, stop ratio, the shuffled control and gate replay.
  const auto summaries = summarize(results.all);
  const Table main_table = write_success_tables(summaries, ctx.plan, cfg, tables);
  if (const Table choices = choice_table(results.all); !choices.rows.empty()) write_table(choices, tables, "13_choices");
  for (const auto& b : ctx.plan.backbones) {
    write_timing_table(results, ctx, b, tables);
    write_stop_table(results, ctx, settings, b, tables);
    write_shuffled_table(results, summaries, ctx, b, tables);
    const LabelledEpisodes replay = read_gate_replays(ctx, settings, b);
    if (replay.empty()) continue;
    write_gate_replay_table(replay, ctx, b, tables);
    write_gate_replay_plot(replay, tau, b, plots);
  }

  // Plots over every setting, the metadata, then report.md.
  write_gate_plots(results, tau, plots);
  write_success_bars(results, plots);
  write_report_meta(base_cfg, ctx, report_dir);
  return {write_report(report_dir), main_table};
}

}  // namespace mvam::eval::pipeline
