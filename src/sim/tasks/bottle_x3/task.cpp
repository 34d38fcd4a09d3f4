// bottle x3 (LIBERO-Mem): three placements of the bottle back on its plate.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_bottle_x3() {
  return make_repeat_task("bottle_x3", "pick up the bottle and place it back on the plate 3 times", ObjectKind::Bottle,
                          3, 185, 370);
}
}  // namespace mvam::sim
