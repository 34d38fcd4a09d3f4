#include "memoryvam/eval/checkpoint_demo.h"

#include <chrono>
#include <filesystem>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/eval/choice_table.h"
#include "memoryvam/eval/plot.h"
#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/rollout_result.h"
#include "memoryvam/eval/success_table.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"

namespace mvam::eval {

namespace fs = std::filesystem;

CheckpointDemoPlan CheckpointDemoPlan::from(const core::Config& cfg) {
  CheckpointDemoPlan p;
  const std::string dir = cfg.get_or<std::string>("demo.checkpoints", "models/membench");
  p.full_checkpoint = dir + "/full.safetensors";
  p.none_checkpoint = dir + "/none.safetensors";
  for (const auto& f : {p.full_checkpoint, p.none_checkpoint})
    if (!fs::is_regular_file(f))
      throw Error(f + ": no trained checkpoint here; set demo.checkpoints to the folder holding full.safetensors and "
                  "none.safetensors, or train from scratch with `memoryvam demo --train`");
  p.out_dir = cfg.get_or<std::string>("demo.out_dir", "runs/demo") + "/checkpoints";
  p.tasks = cfg.get_or<std::vector<std::string>>("demo.tasks", {});
  p.base_task = cfg.get_or<std::string>("demo.base_task", "");
  p.episodes = cfg.get_or<int64_t>("demo.checkpoint_episodes", p.episodes);
  p.seed_base = cfg.get_or<int64_t>("eval.seed_base", p.seed_base);
  p.num_envs = cfg.get_or<int64_t>("eval.num_envs", p.num_envs);
  if (p.tasks.empty()) throw Error("demo.tasks is empty; name the memory tasks to evaluate");
  for (const auto& t : p.tasks) sim::find_task(t);
  if (!p.base_task.empty()) sim::find_task(p.base_task);
  if (p.episodes < 1 || p.num_envs < 1) throw Error("demo.eval_episodes and eval.num_envs must be >= 1");
  return p;
}

namespace {

// A policy as the demo evaluates it (each checkpoint loaded once, reused for the base skill).
struct Setting {
  std::string label;
  policy::Policy policy;
};

std::vector<metrics::EpisodeResult> evaluate(Setting& s, const std::vector<std::string>& tasks,
                                             const CheckpointDemoPlan& plan, bool oracle_stop,
                                             const std::string& label) {
  policy::Policy& pol = s.policy;
  std::vector<metrics::EpisodeResult> out;
  for (const auto& task : tasks) {
    RolloutOptions ro;
    ro.episodes = plan.episodes;
    ro.seed_base = plan.seed_base;
    ro.num_envs = plan.num_envs;
    ro.oracle_stop = oracle_stop;
    ro.variant = label;
    ro.backbone = pol.model()->kind;
    ro.video_dir = oracle_stop ? "" : plan.out_dir + "/videos";
    ro.videos = oracle_stop ? 0 : 1;  // the first seed, the same for every setting
    const auto eps = run_rollouts(pol, task, ro);
    out.insert(out.end(), eps.begin(), eps.end());
  }
  return out;
}

// One row per setting: success % and its 95 % Wilson interval per task, then the average over tasks.
Table success_with_intervals(const std::vector<TaskSummary>& summaries, const std::vector<std::string>& settings,
                             const std::vector<std::string>& tasks, const std::string& title) {
  Table t;
  t.title = title;
  t.columns = {"setting"};
  for (const auto& task : tasks) {
    t.columns.push_back(task + " %");
    t.columns.push_back(task + " 95 % CI");
  }
  if (tasks.size() > 1) t.columns.push_back("avg %");
  for (const auto& v : settings) {
    std::vector<Cell> row{Cell::text(v)};
    double sum = 0;
    for (const auto& task : tasks) {
      auto it = std::find_if(summaries.begin(), summaries.end(),
                             [&](const TaskSummary& s) { return s.variant == v && s.task == task; });
      if (it == summaries.end()) throw Error("checkpoint demo: no results for " + v + " on " + task);
      row.push_back(Cell::number(100.0 * it->success_rate, 1));
      row.push_back(Cell::text(fmt::format("[{:.1f}, {:.1f}]", 100.0 * it->success_lo, 100.0 * it->success_hi)));
      sum += it->success_rate;
    }
    if (tasks.size() > 1) row.push_back(Cell::number(100.0 * sum / static_cast<double>(tasks.size()), 1));
    t.rows.push_back(std::move(row));
  }
  return t;
}

// The full model's q over its first episode of a counting task (else the first task), t* and τ marked.
std::string gate_plot(const std::vector<metrics::EpisodeResult>& full, double tau, const std::string& dir) {
  auto it = std::find_if(full.begin(), full.end(), [](const metrics::EpisodeResult& e) {
    return e.task.find("x3") != std::string::npos && !e.gate_trace.empty();
  });
  if (it == full.end())
    it = std::find_if(full.begin(), full.end(), [](const metrics::EpisodeResult& e) { return !e.gate_trace.empty(); });
  if (it == full.end()) return "";
  LinePlot p;
  p.title = fmt::format("Cue Gate q, {} seed {} (full model; {})", it->task, it->seed, to_string(it->end_reason));
  p.x_label = "control step";
  p.y_label = "q";
  LineSeries s{"q", {}, it->gate_trace};
  for (size_t t = 0; t < s.y.size(); ++t) s.x.push_back(static_cast<double>(t));
  p.series.push_back(s);
  p.hlines.push_back({tau, "τ"});
  if (it->completion_step >= 0) p.vlines.push_back(static_cast<double>(it->completion_step));
  p.y_min = 0.0;
  p.y_max = 1.0;
  const std::string path = fmt::format("{}/gate_{}.png", dir, it->task);
  write_line_plot(p, path);
  return path;
}

}  // namespace

CheckpointDemoResult run_checkpoint_demo(const CheckpointDemoPlan& plan) {
  const auto start = std::chrono::steady_clock::now();
  core::make_dirs(plan.out_dir);
  std::vector<Setting> settings;
  settings.push_back({"none", policy::Policy::load(plan.none_checkpoint)});
  settings.push_back({"full", policy::Policy::load(plan.full_checkpoint)});
  settings.push_back({"full_shuffled", policy::Policy::load(plan.full_checkpoint, {"recap.shuffle_history=true"})});
  // The memory tasks, every setting from the same seeds.
  std::vector<metrics::EpisodeResult> all, full;
  std::vector<std::string> labels;
  for (auto& s : settings) {
    spdlog::info("demo: {} on {} ({} episodes per task)", s.label, fmt::join(plan.tasks, ", "), plan.episodes);
    auto eps = evaluate(s, plan.tasks, plan, /*oracle_stop=*/false, s.label);
    write_episodes_json(plan.out_dir + "/episodes_" + s.label + ".json", eps);
    if (s.label == "full") full = eps;
    all.insert(all.end(), eps.begin(), eps.end());
    labels.push_back(s.label);
  }
  Table success = success_with_intervals(summarize(all), labels, plan.tasks,
                                         "Success on the memory tasks (same seeds for every setting)");
  success.notes.push_back(fmt::format("{} episodes per cell, seeds {} … {}; full_shuffled: the full policy reading a "
                                      "randomly permuted history",
                                      plan.episodes, plan.seed_base, plan.seed_base + plan.episodes - 1));
  write_table(success, plan.out_dir, "success");
  std::string summary = to_markdown(success);
  // Which cup the shell-game episodes chose, against the chance of each setting's leaning.
  if (const Table choices = choice_table(all); !choices.rows.empty()) {
    write_table(choices, plan.out_dir, "choices");
    summary += "\n" + to_markdown(choices);
  }
  // The base skill: the environment stops each episode when its last subgoal counts.
  if (!plan.base_task.empty()) {
    std::vector<metrics::EpisodeResult> base;
    for (size_t i : {0, 1}) {
      auto eps = evaluate(settings[i], {plan.base_task}, plan, /*oracle_stop=*/true,
                          settings[i].label + " (oracle stop)");
      base.insert(base.end(), eps.begin(), eps.end());
    }
    write_episodes_json(plan.out_dir + "/episodes_base_skill.json", base);
    Table t = success_with_intervals(summarize(base), {"none (oracle stop)", "full (oracle stop)"}, {plan.base_task},
                                     "Base skill: " + plan.base_task + " with the oracle stop");
    write_table(t, plan.out_dir, "base_skill");
    summary += "\n" + to_markdown(t);
  }
  const std::string plot = gate_plot(full, settings[1].policy.config().tau, plan.out_dir);
  // report.md: the tables, the plot, the videos and where the checkpoints came from.
  std::string md = "# memoryvam demo: trained checkpoints\n\nCheckpoints: `" + plan.full_checkpoint + "`, `" +
                   plan.none_checkpoint + "` (how they were made: the README.md beside them).\n\n" + summary;
  if (!plot.empty()) md += "\n![Cue Gate](" + fs::path(plot).filename().string() + ")\n";
  md += "\nVideos of the first seed per setting: `videos/`.\n";
  const std::string report = plan.out_dir + "/report.md";
  core::write_file_atomic(report, md);
  CheckpointDemoResult r;
  r.report_path = report;
  r.summary_markdown = summary;
  r.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

}  // namespace mvam::eval
