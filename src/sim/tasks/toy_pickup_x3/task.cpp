// Toy Pickup x3 (the paper's real-robot task): pick the toy up and put it down three times.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_toy_pickup_x3() {
  return make_toy_pickup_task("toy_pickup_x3", "pick up the toy and put it back down 3 times", 3, 180);
}
}  // namespace mvam::sim
