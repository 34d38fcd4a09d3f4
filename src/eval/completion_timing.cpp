#include "memoryvam/eval/completion_timing.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include "memoryvam/core/error.h"

namespace mvam::eval {

std::optional<int64_t> first_crossing(const std::vector<double>& trace, double threshold) {
  for (size_t i = 0; i < trace.size(); ++i)
    if (trace[i] >= threshold) return static_cast<int64_t>(i);
  return std::nullopt;
}

TimingError completion_timing(const std::vector<double>& gate_trace, int64_t t_star, double threshold) {
  if (t_star < 0) throw Error("completion timing: t* = " + std::to_string(t_star) + " (the episode never completed)");
  TimingError e;
  e.threshold = threshold;
  e.fire_step = first_crossing(gate_trace, threshold);
  if (e.fire_step) {
    e.signed_error = *e.fire_step - t_star;
    e.abs_error = std::llabs(*e.signed_error);
  }
  return e;
}

TimingSummary summarize_timing(const std::vector<EpisodeResult>& episodes, double threshold) {
  TimingSummary s;
  s.threshold = threshold;
  std::vector<double> errors;
  double t_star_sum = 0, signed_sum = 0;
  for (const auto& ep : episodes) {
    if (ep.completion_step < 0 || ep.gate_trace.empty()) continue;
    ++s.episodes;
    t_star_sum += static_cast<double>(ep.completion_step);
    const auto e = completion_timing(ep.gate_trace, ep.completion_step, threshold);
    if (!e.abs_error) continue;
    errors.push_back(static_cast<double>(*e.abs_error));
    signed_sum += static_cast<double>(*e.signed_error);
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  s.mean_t_star = s.episodes ? t_star_sum / static_cast<double>(s.episodes) : nan;
  s.fired = static_cast<int64_t>(errors.size());
  if (errors.empty()) {
    s.mean_abs_error = s.median_abs_error = s.mean_signed_error = nan;
    return s;
  }
  double sum = 0;
  for (double x : errors) sum += x;
  s.mean_abs_error = sum / errors.size();
  s.mean_signed_error = signed_sum / errors.size();
  std::sort(errors.begin(), errors.end());
  const size_t n = errors.size();
  s.median_abs_error = n % 2 ? errors[n / 2] : 0.5 * (errors[n / 2 - 1] + errors[n / 2]);
  return s;
}

Table completion_timing_table(const std::vector<std::pair<std::string, std::vector<EpisodeResult>>>& settings,
                              const std::vector<double>& thresholds, const std::string& title) {
  Table t;
  t.title = title;
  t.columns = {"setting", "completed episodes", "mean t*"};
  for (double th : thresholds) {
    char buf[64];
    std::snprintf(buf, sizeof(buf), "%g", th);
    t.columns.push_back(std::string("|Δ| @ q ≥ ") + buf);
    t.columns.push_back(std::string("Δ @ ") + buf);
    t.columns.push_back(std::string("fired @ ") + buf + " (%)");
  }
  // Episodes the gate ended before the task completed have no t*, so |Δ| cannot see them; their share says how
  // often the gate was early enough to lose the episode.
  t.columns.push_back("episodes");
  t.columns.push_back("gate stop before completion (%)");
  for (const auto& [label, eps] : settings) {
    // The episode count and t* do not depend on the threshold.
    const auto all = summarize_timing(eps, 0.5);
    std::vector<Cell> row{Cell::text(label), Cell::integer(all.episodes),
                          all.episodes ? Cell::number(all.mean_t_star, 1) : Cell::missing()};
    for (double th : thresholds) {
      const auto s = summarize_timing(eps, th);
      row.push_back(s.fired ? Cell::number(s.mean_abs_error, 1) : Cell::missing());
      row.push_back(s.fired ? Cell::number(s.mean_signed_error, 1) : Cell::missing());
      row.push_back(s.episodes ? Cell::number(100.0 * s.fired / s.episodes, 1) : Cell::missing());
    }
    const auto early = std::count_if(eps.begin(), eps.end(), [](const EpisodeResult& e) {
      return e.end_reason == EndReason::kGate && e.completion_step < 0;
    });
    row.push_back(Cell::integer(static_cast<long long>(eps.size())));
    row.push_back(eps.empty() ? Cell::missing() : Cell::number(100.0 * early / eps.size(), 1));
    t.rows.push_back(std::move(row));
  }
  t.notes.push_back("mean over completed episodes whose gate reached the threshold; — = none did; "
                    "Δ = fire step − t* (negative: the gate fired early); the last column is the share of all "
                    "episodes that the gate ended before their task completed (no t*, so not in |Δ|)");
  return t;
}

}  // namespace mvam::eval
