// bottle->plate (LIBERO-Mem): the bottle starts on the plate; lift it off and put it back once.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_bottle_plate() {
  return make_repeat_task("bottle_plate", "pick up the bottle and place it back on the plate", ObjectKind::Bottle, 1,
                          145, 290);
}
}  // namespace mvam::sim
