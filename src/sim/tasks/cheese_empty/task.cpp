// cheese+empty (LIBERO-Mem): the cream cheese into the nearest basket, then the other (empty) basket to the centre.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_cheese_empty() { return make_basket_task("cheese_empty", true); }
}  // namespace mvam::sim
