// Toy Pickup x5 (the paper's real-robot task): pick the toy up and put it down five times.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_toy_pickup_x5() {
  return make_toy_pickup_task("toy_pickup_x5", "pick up the toy and put it back down 5 times", 5, 280);
}
}  // namespace mvam::sim
