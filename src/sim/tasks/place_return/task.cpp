// Place and Return (the paper's real-robot task): the toy onto the plate, then back to its unmarked start spot.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_place_return() {
  PlaceFamily f;
  f.name = "place_return";
  f.instruction = "move the toy onto the plate, then put it back where it started";
  f.origin = "real-robot";
  f.max_steps = 150;
  f.objects = {{"toy", ObjectKind::Toy, {0.95f, 0.8f, 0.1f, 1}}};
  f.num_plates = 1;
  f.subgoals = {"toy on the plate", "toy back at its start spot (within 3 cm)"};
  f.layout = [](std::mt19937_64& rng) {
    PlaceFamily::Layout l;
    // Plate and toy on opposite halves of the table (the side is the episode's choice), about 25 cm apart.
    const double side = uniform(rng, -1, 1) < 0 ? -1.0 : 1.0;
    l.plates = {{jitter(rng, -0.02), side * jitter(rng, 0.13), 0.0}};
    l.start_plate = {-1};
    l.start_pos = {{jitter(rng, 0.0), -side * jitter(rng, 0.12), 0.0}};
    l.moves = {{0, 0, 0}, {0, -1, 0}};
    return l;
  };
  return make_place_task(std::move(f));
}
}  // namespace mvam::sim
