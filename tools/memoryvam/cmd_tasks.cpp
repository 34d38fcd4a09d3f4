// memoryvam tasks: the benchmark's task registry with instructions, horizons and subgoals.
#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/sim/task.h"

namespace mvam::cli {

void add_tasks_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("tasks", "list the simulated tasks with instruction and horizon");
  auto verbose = std::make_shared<bool>(false);
  cmd->add_flag("-v,--verbose", *verbose, "also list each task's subgoals");
  cmd->callback([verbose] {
    fmt::print("{} tasks at {} Hz (horizon = max control steps)\n", sim::task_registry().size(), sim::kControlHz);
    fmt::print("{:<14} {:>7} {:>5}  {:<10}  {}\n", "task", "horizon", "goals", "origin", "instruction");
    for (const auto& t : sim::task_registry()) {
      fmt::print("{:<14} {:>7} {:>5}  {:<10}  {}\n", t.name, t.max_steps, t.goal_length, t.origin, t.instruction);
      if (*verbose)
        for (size_t i = 0; i < t.subgoals.size(); ++i) fmt::print("{:>30}{}. {}\n", "", i + 1, t.subgoals[i]);
    }
  });
}

}  // namespace mvam::cli
