// Shell Game (the paper's real-robot task): the toy under one of three identical cups, 1-3 scripted swaps while
// the robot waits, then the robot lifts the cup that hides the toy (lifting another cup fails the episode).
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_shell_game() { return make_shell_game_task(); }
}  // namespace mvam::sim
