// Toy Pickup x1 (the paper's real-robot task): pick the toy up and put it down once.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_toy_pickup_x1() {
  return make_toy_pickup_task("toy_pickup_x1", "pick up the toy and put it back down", 1, 80);
}
}  // namespace mvam::sim
