// bowl x7 (LIBERO-Mem): seven placements of the bowl back on its plate.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_bowl_x7() {
  return make_repeat_task("bowl_x7", "pick up the bowl and place it back on the plate 7 times", ObjectKind::Bowl, 7,
                          328, 655);
}
}  // namespace mvam::sim
