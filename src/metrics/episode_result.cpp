#include "memoryvam/metrics/episode_result.h"

#include "memoryvam/core/error.h"

namespace mvam::metrics {

EndReason env_end_reason(const std::string& env_reason) {
  if (env_reason == "overshoot") return EndReason::kOvershoot;
  if (env_reason == "t_max") return EndReason::kTMax;
  return EndReason::kEnvDone;
}

std::string to_string(EndReason reason) {
  switch (reason) {
    case EndReason::kGate: return "gate";
    case EndReason::kTMax: return "t_max";
    case EndReason::kOvershoot: return "overshoot";
    case EndReason::kEnvDone: return "env_done";
  }
  return "unknown";
}

EndReason parse_end_reason(const std::string& name) {
  for (EndReason r : all_end_reasons())
    if (to_string(r) == name) return r;
  throw Error("end reason '" + name + "' is unknown; use gate, t_max, overshoot or env_done");
}

const std::vector<EndReason>& all_end_reasons() {
  static const std::vector<EndReason> reasons{EndReason::kGate, EndReason::kTMax, EndReason::kOvershoot,
                                              EndReason::kEnvDone};
  return reasons;
}

double EpisodeResult::tiered_success() const {
  return subgoals_total > 0 ? static_cast<double>(subgoals_done) / static_cast<double>(subgoals_total) : 0.0;
}

void EpisodeResult::validate() const {
  const std::string who = "episode (task '" + task + "', seed " + std::to_string(seed) + ")";
  if (task.empty()) throw Error("episode: empty task name");
  if (subgoals_total < 0 || subgoals_done < 0 || subgoals_done > subgoals_total)
    throw Error(who + ": subgoals_done " + std::to_string(subgoals_done) + " must lie in [0, subgoals_total = " +
                std::to_string(subgoals_total) + "]");
  if (steps < 0) throw Error(who + ": negative step count");
  if (completion_step < -1) throw Error(who + ": completion_step must be -1 (never) or a step index");
  // q of a step the episode did not run (a lockstep batch keeps stepping an ended environment) must not be kept.
  if (static_cast<int64_t>(gate_trace.size()) > steps + 1)
    throw Error(who + ": gate_trace has " + std::to_string(gate_trace.size()) + " values for " +
                std::to_string(steps) + " steps (at most steps + 1)");
  for (double q : gate_trace)
    if (!(q >= 0.0 && q <= 1.0)) throw Error(who + ": gate_trace value outside [0, 1]");
}

}  // namespace mvam::metrics
