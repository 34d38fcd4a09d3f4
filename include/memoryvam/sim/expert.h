#pragma once
// Scripted experts: one per task, acting from the true simulator state through the same 7-D action as a policy.
//
//   auto expert = mvam::sim::make_expert(env.task().name);
//   mvam::sim::Action a = expert->act(env);   // re-plans by itself when env.episode_id() changes
#include <memory>
#include <string>

#include "memoryvam/sim/env.h"

namespace mvam::sim {

class Expert {
 public:
  virtual ~Expert() = default;
  /// The next action for the env's current state; the expert keeps its own plan (phase) between calls.
  virtual Action act(const Env& env) = 0;
};

/// The scripted expert for `task` (throws mvam::Error for an unknown task).
std::unique_ptr<Expert> make_expert(const std::string& task);

}  // namespace mvam::sim
