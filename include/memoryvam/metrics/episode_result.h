#pragma once
// One closed-loop episode as a plain record: what the evaluator fills in and every episode metric reads.
//
//   mvam::metrics::EpisodeResult r;
//   r.task = "bowl_x3"; r.seed = 100007; r.variant = "full"; r.backbone = "unet";
//   r.success = true; r.subgoals_done = 3; r.subgoals_total = 3; r.steps = 288;
//   r.end_reason = mvam::metrics::EndReason::kGate; r.gate_trace = {0.01, 0.02, ..., 0.93};
//   r.validate();   // throws mvam::Error on out-of-range fields
//
// The record lives with the metrics (completion timing reads its gate trace and t*) so that they depend on core
// alone; its files (JSON, JSON lines, CSV) are eval's (eval/rollout_result.h).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace mvam::metrics {

/// Why an episode ended.
enum class EndReason {
  /// The Cue Gate fired: q ≥ τ.
  kGate,
  /// The step budget ran out (t = t_max).
  kTMax,
  /// The final subgoal's predicate turned false again after success (LIBERO-Mem overshoot failure).
  kOvershoot,
  /// The environment ended the episode for another reason (e.g. an object fell off the table).
  kEnvDone,
};

/// "gate", "t_max", "overshoot", "env_done".
std::string to_string(EndReason reason);
/// The reason of an episode the environment ended, from the env's end_reason: "overshoot" and "t_max" are theirs,
/// anything else is kEnvDone.
EndReason env_end_reason(const std::string& env_reason);
/// Inverse of to_string; throws mvam::Error naming the bad value and the accepted ones.
EndReason parse_end_reason(const std::string& name);
/// All reasons in their canonical (table column) order.
const std::vector<EndReason>& all_end_reasons();

/// One closed-loop episode.
struct EpisodeResult {
  /// Task registry name (e.g. "bowl_x3").
  std::string task;
  /// Seed of the initial state (disjoint from training seeds).
  int64_t seed = 0;
  /// Memory variant: "none", "pathway1", "pathway2", "full" (or any label, e.g. "full_shuffled").
  std::string variant;
  /// Video backbone: "unet" or "dit".
  std::string backbone;
  /// True when every subgoal was satisfied and no failure (overshoot) followed.
  bool success = false;
  /// Satisfied subgoals and the goal length; tiered success = subgoals_done / subgoals_total.
  int64_t subgoals_done = 0;
  int64_t subgoals_total = 0;
  /// Control steps executed.
  int64_t steps = 0;
  EndReason end_reason = EndReason::kTMax;
  /// The environment's own word when it ended the episode (sim::StepResult::end_reason: "success", "overshoot",
  /// "wrong_choice", "knocked_over", ...), which end_reason folds into kEnvDone / kOvershoot; empty when the Cue
  /// Gate or t_max ended it.
  std::string env_reason;
  /// Cue Gate probability q per control step while the episode ran, at most steps + 1 values (may be empty when
  /// the variant has no gate).
  std::vector<double> gate_trace;
  /// True completion step t* from the environment (first step the last subgoal counted), or -1 if never.
  int64_t completion_step = -1;
  /// The task's facts at the episode's end (sim::Env::task_facts, e.g. the shell game's "answer" and "choice"
  /// slots); empty for tasks without any. Kept in the JSON files, not in the CSV's fixed columns.
  std::map<std::string, int64_t> task_facts;

  /// subgoals_done / subgoals_total (0 when the goal length is 0).
  double tiered_success() const;
  /// Throws mvam::Error when a field is out of range (negative counts, done > total, empty task, a gate trace longer
  /// than steps + 1).
  void validate() const;
};

}  // namespace mvam::metrics
