// bowl x3 (LIBERO-Mem): three identical-looking placements of the bowl back on its plate.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_bowl_x3() {
  return make_repeat_task("bowl_x3", "pick up the bowl and place it back on the plate 3 times", ObjectKind::Bowl, 3,
                          160, 320);
}
}  // namespace mvam::sim
