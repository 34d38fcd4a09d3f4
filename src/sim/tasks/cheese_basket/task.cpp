// cheese->basket (LIBERO-Mem): the cream cheese into the nearest basket, then that basket to the centre.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_cheese_basket() { return make_basket_task("cheese_basket", false); }
}  // namespace mvam::sim
