// swap2 (LIBERO-Mem): two identical bowls on two of three plates; swap them through the empty plate.
// Moves: A (left occupied plate) -> empty, B -> A's plate, A -> B's plate. The end state looks like the start.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_swap2() {
  PlaceFamily f;
  f.name = "swap2";
  f.instruction = "swap the 2 bowls on their plates using the empty plate";
  f.origin = "LIBERO-Mem";
  f.max_steps = 240;
  f.reference_steps_20hz = 480;
  const std::array<float, 4> red{0.8f, 0.3f, 0.25f, 1};
  f.objects = {{"bowl0", ObjectKind::Bowl, red}, {"bowl1", ObjectKind::Bowl, red}};
  f.num_plates = 3;
  f.subgoals = {"first bowl on the empty plate", "second bowl on the first bowl's plate",
                "first bowl on the second bowl's plate"};
  f.layout = [](std::mt19937_64& rng) {
    PlaceFamily::Layout l;
    l.plates = plate_row(rng, 3, 0.16);
    const int empty = std::uniform_int_distribution<int>(0, 2)(rng);
    std::vector<int> occupied;
    for (int i = 0; i < 3; ++i)
      if (i != empty) occupied.push_back(i);
    l.start_plate = occupied;
    for (int p : occupied)
      l.start_pos.push_back({l.plates[p][0] + uniform(rng, -0.008, 0.008), l.plates[p][1] + uniform(rng, -0.008, 0.008), 0});
    l.moves = {{0, empty, 0}, {1, occupied[0], 0}, {0, occupied[1], 0}};
    return l;
  };
  return make_place_task(std::move(f));
}
}  // namespace mvam::sim
