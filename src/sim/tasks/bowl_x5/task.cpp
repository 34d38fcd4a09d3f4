// bowl x5 (LIBERO-Mem): five placements of the bowl back on its plate.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_bowl_x5() {
  return make_repeat_task("bowl_x5", "pick up the bowl and place it back on the plate 5 times", ObjectKind::Bowl, 5,
                          225, 450);
}
}  // namespace mvam::sim
