#pragma once
// The benchmark's tasks: an explicit registry of fifteen memory-dependent tabletop tasks (docs/benchmark.md).
//
//   for (const auto& t : mvam::sim::task_registry()) fmt::print("{}: {} ({} steps)\n", t.name, t.instruction, t.max_steps);
//   const auto& spec = mvam::sim::find_task("bowl_x3");   // throws mvam::Error listing the valid names
//
// Each task lives in its own folder src/sim/tasks/<name>/ (code; the MJCF scene is generated from it).
#include <string>
#include <vector>

namespace mvam::sim {

/// Control rate of every task (Hz): one env step = one action = kPhysicsStepsPerControl physics steps.
inline constexpr double kControlHz = 10.0;
/// Physics timestep (s). 4 ms held every expert grasp (docs/benchmark.md) at half the cost of 2 ms.
inline constexpr double kPhysicsTimestep = 0.004;
/// Physics steps per control step (25 at 10 Hz and 4 ms).
inline constexpr int kPhysicsStepsPerControl = static_cast<int>(1.0 / (kControlHz * kPhysicsTimestep) + 0.5);

/// The static description of a task; everything an outside caller needs to list, run and score it.
struct TaskSpec {
  std::string name;         ///< registry key, e.g. "bowl_x3"
  std::string instruction;  ///< language instruction given to the policy
  int max_steps = 0;        ///< horizon t_max in control steps at kControlHz
  int goal_length = 0;      ///< number of subgoals (tiered success = satisfied / goal_length)
  std::vector<std::string> subgoals;  ///< one description per subgoal, in order
  std::string origin;       ///< "LIBERO-Mem" (simulation analogue) or "real-robot" (the paper's real tasks)
  int reference_steps_20hz = 0;  ///< LIBERO-Mem's horizon at 20 Hz, 0 for the real-robot tasks
};

/// All fifteen tasks in a fixed order (the ten LIBERO-Mem analogues first).
const std::vector<TaskSpec>& task_registry();
/// The task named `name`; throws mvam::Error naming the valid tasks otherwise.
const TaskSpec& find_task(const std::string& name);
/// Names in registry order.
std::vector<std::string> task_names();

}  // namespace mvam::sim
