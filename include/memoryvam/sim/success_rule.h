#pragma once
// LIBERO-Mem's success rule, scaled to kControlHz (docs/benchmark.md).
//
// Subgoals are satisfied in order. The pending subgoal counts when its predicate has held for more than n_true
// consecutive steps after having been false for more than n_false consecutive steps (both counted since the
// subgoal became pending), so an object that starts on its target and never leaves does not count. After the last
// subgoal, its predicate turning false for more than n_overshoot steps fails the episode (overshoot).
// Tiered success = satisfied / goal_length.
#include <string>
#include <vector>

namespace mvam::sim {

/// Counter thresholds in control steps. Defaults: LIBERO-Mem's 5 / 15 / 5 steps at 20 Hz, i.e. 0.25 s / 0.75 s /
/// 0.25 s, rounded to "more than" counts at 10 Hz (held >= 3 steps, false >= 8 steps, overshoot >= 3 steps).
struct SuccessRuleOptions {
  int n_true = 2;
  int n_false = 7;
  int n_overshoot = 2;
};

class SuccessRule {
 public:
  explicit SuccessRule(int goal_length, SuccessRuleOptions options = {});

  /// Feeds one control step. `holds[i]` is whether subgoal i's predicate holds now (size goal_length).
  void update(const std::vector<bool>& holds);
  /// Marks the episode failed for a task-specific reason (e.g. "wrong_choice"); no further progress counts.
  void fail(const std::string& reason);

  int satisfied() const { return satisfied_; }
  int goal_length() const { return goal_length_; }
  double tiered() const { return goal_length_ ? double(satisfied_) / goal_length_ : 0.0; }
  bool complete() const { return satisfied_ == goal_length_; }
  bool failed() const { return !failure_.empty(); }
  /// "" while running, "overshoot" or the reason given to fail().
  const std::string& failure() const { return failure_; }
  /// Steps since the last subgoal was satisfied without overshoot (0 while incomplete).
  int steps_since_complete() const { return since_complete_; }

 private:
  int goal_length_;
  SuccessRuleOptions options_;
  int satisfied_ = 0;
  int false_run_ = 0;
  int true_run_ = 0;
  bool armed_ = false;
  int since_complete_ = 0;
  std::string failure_;
};

}  // namespace mvam::sim
