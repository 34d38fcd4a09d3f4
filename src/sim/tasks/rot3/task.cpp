// rot3 (LIBERO-Mem): three identical bowls on three of four plates; rotate them one place to the right (the
// rightmost to the leftmost occupied plate) through the empty plate. Four moves; the end state looks like the start.
#include "sim/task_instance.h"

namespace mvam::sim {
std::unique_ptr<TaskInstance> make_task_rot3() {
  PlaceFamily f;
  f.name = "rot3";
  f.instruction = "rotate the 3 bowls on their plates from left to right using the empty plate";
  f.origin = "LIBERO-Mem";
  f.max_steps = 338;
  f.reference_steps_20hz = 675;
  const std::array<float, 4> red{0.8f, 0.3f, 0.25f, 1};
  f.objects = {{"bowl0", ObjectKind::Bowl, red}, {"bowl1", ObjectKind::Bowl, red}, {"bowl2", ObjectKind::Bowl, red}};
  f.num_plates = 4;
  f.subgoals = {"right bowl on the empty plate", "middle bowl on the right plate", "left bowl on the middle plate",
                "right bowl on the left plate"};
  f.layout = [](std::mt19937_64& rng) {
    PlaceFamily::Layout l;
    l.plates = plate_row(rng, 4, 0.15);
    const int empty = std::uniform_int_distribution<int>(0, 3)(rng);
    std::vector<int> occ;  // occupied plates, left to right; bowl i starts on occ[i]
    for (int i = 0; i < 4; ++i)
      if (i != empty) occ.push_back(i);
    l.start_plate = occ;
    for (int p : occ)
      l.start_pos.push_back({l.plates[p][0] + uniform(rng, -0.008, 0.008), l.plates[p][1] + uniform(rng, -0.008, 0.008), 0});
    l.moves = {{2, empty, 0}, {1, occ[2], 0}, {0, occ[1], 0}, {2, occ[0], 0}};
    return l;
  };
  return make_place_task(std::move(f));
}
}  // namespace mvam::sim
