// bowl->plate (LIBERO-Mem): the bowl starts on the plate; lift it off and put it back once.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_bowl_plate() {
  return make_repeat_task("bowl_plate", "pick up the bowl and place it back on the plate", ObjectKind::Bowl, 1, 100, 200);
}
}  // namespace mvam::sim
