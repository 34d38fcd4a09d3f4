// LIBERO-Mem's subgoal counters and overshoot failure (include/memoryvam/sim/success_rule.h).
#include "memoryvam/sim/success_rule.h"

#include "memoryvam/core/error.h"

namespace mvam::sim {

SuccessRule::SuccessRule(int goal_length, SuccessRuleOptions options) : goal_length_(goal_length), options_(options) {
  if (goal_length < 1) throw Error("SuccessRule: goal_length must be >= 1, got " + std::to_string(goal_length));
  if (options.n_true < 0 || options.n_false < 0 || options.n_overshoot < 0)
    throw Error("SuccessRule: counter thresholds must be >= 0");
}

void SuccessRule::update(const std::vector<bool>& holds) {
  if (static_cast<int>(holds.size()) != goal_length_)
    throw Error("SuccessRule::update: expected " + std::to_string(goal_length_) + " predicate values, got " +
                std::to_string(holds.size()));
  if (failed()) return;
  // After the last subgoal: watch its predicate for an overshoot.
  if (complete()) {
    if (holds.back()) {
      false_run_ = 0;
    } else if (++false_run_ > options_.n_overshoot) {
      failure_ = "overshoot";
      return;
    }
    ++since_complete_;
    return;
  }
  // The pending subgoal: arm on a long enough false run, count on a long enough true run after arming.
  const bool h = holds[satisfied_];
  if (h) {
    ++true_run_;
    false_run_ = 0;
  } else {
    ++false_run_;
    true_run_ = 0;
    if (false_run_ > options_.n_false) armed_ = true;
  }
  if (armed_ && true_run_ > options_.n_true) {
    ++satisfied_;
    armed_ = false;
    true_run_ = 0;
    false_run_ = 0;
    since_complete_ = 0;
  }
}

void SuccessRule::fail(const std::string& reason) {
  if (failure_.empty()) failure_ = reason.empty() ? "failed" : reason;
}

}  // namespace mvam::sim
