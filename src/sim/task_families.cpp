// The three task families: pick-and-place sequences, cheese-and-baskets, and the shell game.
#include <algorithm>
#include <cmath>

#include "memoryvam/core/error.h"
#include "task_instance.h"

namespace mvam::sim {

namespace {

constexpr double kUpright = 0.95;        // cos of the largest tilt that still counts as "standing"
constexpr double kOnPlateRadius = 0.035; // object centre within this of the plate centre
constexpr double kLiftedHeight = 0.04;   // a cup counts as lifted when its bottom is this high
constexpr double kKnockedOver = 0.7;     // cos of the tilt (45°) past which a cup counts as knocked over, not lifted

bool on_plate(const World& w, int obj, const Vec3& plate) {
  const Vec3 p = w.pos(obj);
  return dist_xy(p, plate) < kOnPlateRadius && p[2] > kPlateTop - 0.003 && p[2] < kPlateTop + 0.006 &&
         w.upright(obj) > kUpright;
}

bool on_table(const World& w, int obj) {
  const Vec3 p = w.pos(obj);
  return p[2] < 0.004 && w.upright(obj) > kUpright;
}

// ---------------------------------------------------------------------------------------------------------------
// Pick-and-place sequences.
class PlaceTask : public TaskInstance {
 public:
  explicit PlaceTask(PlaceFamily f) : family_(std::move(f)) {
    spec.name = family_.name;
    spec.instruction = family_.instruction;
    spec.max_steps = family_.max_steps;
    spec.origin = family_.origin;
    spec.reference_steps_20hz = family_.reference_steps_20hz;
    spec.subgoals = family_.subgoals;
    spec.goal_length = static_cast<int>(family_.subgoals.size());
    scene.objects = family_.objects;
    scene.num_plates = family_.num_plates;
  }

  void reset(World& w, std::mt19937_64& rng) override {
    layout_ = family_.layout(rng);
    if (static_cast<int>(layout_.moves.size()) != spec.goal_length || layout_.plates.size() != size_t(scene.num_plates))
      throw Error("task " + spec.name + ": layout does not match its goal length or plate count");
    plate_bodies_.clear();
    object_bodies_.clear();
    for (int i = 0; i < scene.num_plates; ++i) {
      plate_bodies_.push_back(w.body("plate" + std::to_string(i)));
      w.set_mocap(plate_bodies_.back(), layout_.plates[i]);
    }
    for (size_t i = 0; i < scene.objects.size(); ++i) {
      object_bodies_.push_back(w.body(scene.objects[i].name));
      Vec3 p = layout_.start_pos[i];
      p[2] = layout_.start_plate[i] >= 0 ? kPlateTop + 0.0005 : 0.0005;
      layout_.start_pos[i] = p;
      w.set_free_pose(object_bodies_.back(), p);
    }
  }

  bool holds(const World& w, const Move& m) const {
    const int obj = object_bodies_[m.object];
    if (m.plate >= 0) return on_plate(w, obj, layout_.plates[m.plate]);
    if (m.plate == -1) return on_table(w, obj) && dist_xy(w.pos(obj), layout_.start_pos[m.object]) < kSpotRadius;
    return on_table(w, obj);
  }

  std::vector<bool> predicates(const World& w) const override {
    std::vector<bool> out;
    for (const auto& m : layout_.moves) out.push_back(holds(w, m));
    return out;
  }

  std::unique_ptr<Expert> expert() const override {
    return std::make_unique<PlanExpert>([](const World&, const TaskInstance& inst) {
      const auto& self = dynamic_cast<const PlaceTask&>(inst);
      std::vector<Phase> plan;
      for (const auto& m : self.layout_.moves) {
        const ObjectSpec& o = self.scene.objects[m.object];
        const double gh = geometry(o.kind).grasp_height;
        append_pick(plan, o.name, gh);
        // Target: the plate, or the start spot (also for "anywhere on the table").
        const Vec3 goal = m.plate >= 0 ? self.layout_.plates[m.plate] : self.layout_.start_pos[m.object];
        const double surface = m.plate >= 0 ? kPlateTop : 0.0;
        append_place(plan, [goal](const World&) { return goal; }, surface, gh, o.name, m.hold);
      }
      append_home(plan);
      return plan;
    });
  }

  const PlaceFamily::Layout& layout() const { return layout_; }

 private:
  PlaceFamily family_;
  PlaceFamily::Layout layout_;
  std::vector<int> plate_bodies_, object_bodies_;
};

// ---------------------------------------------------------------------------------------------------------------
// Cheese and baskets.
constexpr Vec3 kCentre = {-0.03, 0.0, 0.0};

class BasketTask : public TaskInstance {
 public:
  BasketTask(const std::string& name, bool move_empty) : move_empty_(move_empty) {
    spec.name = name;
    spec.instruction = move_empty ? "put the cream cheese in the nearest basket and place the empty basket in the center"
                                  : "put the cream cheese in the nearest basket and place that basket in the center";
    spec.max_steps = 195;
    spec.reference_steps_20hz = 390;
    spec.origin = "LIBERO-Mem";
    spec.subgoals = {"cream cheese in the nearest basket",
                     move_empty ? "the empty basket in the center (cheese still in its basket)"
                                : "that basket in the center with the cheese in it"};
    spec.goal_length = 2;
    scene.objects = {{"cheese", ObjectKind::Cheese, {0.95f, 0.85f, 0.45f, 1}},
                     {"basket0", ObjectKind::Basket, {0.45f, 0.32f, 0.2f, 1}},
                     {"basket1", ObjectKind::Basket, {0.45f, 0.32f, 0.2f, 1}}};
  }

  void reset(World& w, std::mt19937_64& rng) override {
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    cheese_ = w.body("cheese");
    baskets_ = {w.body("basket0"), w.body("basket1")};
    const Vec3 b0 = {jitter(rng, -0.04), jitter(rng, -0.20), 0.0005};
    const Vec3 b1 = {jitter(rng, -0.04), jitter(rng, 0.20), 0.0005};
    // The cheese in front, clearly nearer one basket (|y| >= 7.5 cm).
    const double side = u(rng) < 0 ? -1.0 : 1.0;
    const Vec3 c = {jitter(rng, 0.11), side * jitter(rng, 0.095), 0.0005};
    w.set_free_pose(baskets_[0], b0);
    w.set_free_pose(baskets_[1], b1);
    w.set_free_pose(cheese_, c);
    nearest_ = dist_xy(c, b0) < dist_xy(c, b1) ? 0 : 1;
  }

  bool cheese_in(const World& w, int b) const {
    const Vec3 c = w.pos(cheese_), p = w.pos(baskets_[b]);
    return std::abs(c[0] - p[0]) < 0.025 && std::abs(c[1] - p[1]) < 0.025 && c[2] - p[2] < 0.03 &&
           w.upright(baskets_[b]) > kUpright;
  }
  bool at_centre(const World& w, int b) const {
    return dist_xy(w.pos(baskets_[b]), kCentre) < 0.04 && on_table(w, baskets_[b]);
  }

  std::vector<bool> predicates(const World& w) const override {
    const bool in = cheese_in(w, nearest_);
    const int moved = move_empty_ ? 1 - nearest_ : nearest_;
    return {in, in && at_centre(w, moved)};
  }

  std::unique_ptr<Expert> expert() const override {
    return std::make_unique<PlanExpert>([](const World&, const TaskInstance& inst) {
      const auto& self = dynamic_cast<const BasketTask&>(inst);
      const std::string target = "basket" + std::to_string(self.nearest_);
      const std::string moved = "basket" + std::to_string(self.move_empty_ ? 1 - self.nearest_ : self.nearest_);
      const double floor = 0.008;
      std::vector<Phase> plan;
      append_pick(plan, "cheese", geometry(ObjectKind::Cheese).grasp_height);
      // Into the basket: track the basket's live position; its floor is the surface.
      // Drop it from just above the rim: the open fingers would otherwise press against the walls.
      append_place(plan, [target](const World& w) { return w.pos(target); }, floor,
                   geometry(ObjectKind::Cheese).grasp_height, "cheese", 0, geometry(ObjectKind::Basket).height);
      append_pick(plan, moved, geometry(ObjectKind::Basket).grasp_height);
      append_place(plan, [](const World&) { return kCentre; }, 0.0, geometry(ObjectKind::Basket).grasp_height, moved);
      append_home(plan);
      return plan;
    });
  }

 private:
  bool move_empty_;
  int cheese_ = -1, nearest_ = 0;
  std::array<int, 2> baskets_{};
};

// ---------------------------------------------------------------------------------------------------------------
// Shell game.
constexpr int kRevealSteps = 8, kLowerSteps = 5, kSwapSteps = 12;
constexpr double kRaisedHeight = 0.12;

class ShellGameTask : public TaskInstance {
 public:
  ShellGameTask() {
    spec.name = "shell_game";
    spec.instruction = "watch the cups, then lift the cup that hides the toy";
    spec.max_steps = 150;
    spec.origin = "real-robot";
    spec.subgoals = {"the cup hiding the toy lifted"};
    spec.goal_length = 1;
    for (int i = 0; i < 3; ++i)
      scene.objects.push_back({"cup" + std::to_string(i), ObjectKind::Cup, {0.25f, 0.45f, 0.75f, 1}});
    scene.objects.push_back({"toy", ObjectKind::Toy, {0.95f, 0.8f, 0.1f, 1}});
  }

  void reset(World& w, std::mt19937_64& rng) override {
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::uniform_int_distribution<int> cup(0, 2), count(1, 3);
    const double x = 0.0 + 0.02 * u(rng);
    for (int i = 0; i < 3; ++i) slots_[i] = {x + 0.01 * u(rng), (i - 1) * 0.15 + 0.01 * u(rng), 0.0};
    toy_cup_ = cup(rng);
    chosen_cup_ = -1;
    swaps_.clear();
    const int n = count(rng);
    for (int k = 0; k < n; ++k) {
      const int a = cup(rng);
      int b = cup(rng);
      while (b == a) b = cup(rng);
      swaps_.push_back({std::min(a, b), std::max(a, b)});
    }
    for (int i = 0; i < 3; ++i) cups_[i] = w.body("cup" + std::to_string(i));
    toy_ = w.body("toy");
    // Cup i starts in slot i; after each swap the cups in the two slots trade places.
    slot_of_cup_.assign(1, {0, 1, 2});
    for (const auto& s : swaps_) {
      auto next = slot_of_cup_.back();
      for (auto& slot : next) slot = slot == s[0] ? s[1] : slot == s[1] ? s[0] : slot;
      slot_of_cup_.push_back(next);
    }
  }

  int scripted_steps() const override { return kRevealSteps + kLowerSteps + kSwapSteps * int(swaps_.size()); }

  void scripted(World& w, int t, double f) override {
    const double tau = t + f;
    // Height: raised during the reveal, lowered linearly, then on the table.
    const double z = tau < kRevealSteps ? kRaisedHeight
                     : tau < kRevealSteps + kLowerSteps
                         ? kRaisedHeight * (kRevealSteps + kLowerSteps - tau) / kLowerSteps
                         : 0.0;
    std::array<Vec3, 3> p;
    const double ts = tau - kRevealSteps - kLowerSteps;
    const int k = ts < 0 ? -1 : std::min(int(ts / kSwapSteps), int(swaps_.size()) - 1);
    for (int i = 0; i < 3; ++i) {
      if (k < 0 || ts >= kSwapSteps * double(swaps_.size())) {
        p[i] = slots_[slot_of_cup_[k < 0 ? 0 : swaps_.size()][i]];
        continue;
      }
      // During swap k the two cups move on half circles around their midpoint (one in front, one behind).
      const double phase = std::clamp((ts - k * kSwapSteps) / kSwapSteps, 0.0, 1.0);
      const int from = slot_of_cup_[k][i];
      const auto& s = swaps_[k];
      if (from != s[0] && from != s[1]) {
        p[i] = slots_[from];
        continue;
      }
      const int to = from == s[0] ? s[1] : s[0];
      const Vec3 a = slots_[from], b = slots_[to];
      const Vec3 mid = {(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, 0};
      const double r = dist_xy(a, b) / 2;
      const double base = std::atan2(a[1] - mid[1], a[0] - mid[0]);
      const double angle = base + (from == s[0] ? 1.0 : 1.0) * M_PI * (0.5 - 0.5 * std::cos(M_PI * phase));
      p[i] = {mid[0] + r * std::cos(angle), mid[1] + r * std::sin(angle), 0};
    }
    for (int i = 0; i < 3; ++i) w.set_free_pose(cups_[i], {p[i][0], p[i][1], z + 0.0005});
    w.set_free_pose(toy_, {p[toy_cup_][0], p[toy_cup_][1], 0.0005});
  }

  std::vector<bool> predicates(const World& w) const override { return {lifted(w, cups_[toy_cup_])}; }

  // Knocking a cup over shows what is under it, so it fails the episode whichever cup it is. (A cup on its side has
  // its body origin, the centre of its rim, 4-9 cm up: before this rule a tipped empty cup counted as lifted, a
  // "wrong choice", and a tipped toy cup, propped on the toy at 3.6 cm, counted as nothing.)
  std::string failure(const World& w) const override {
    for (int i = 0; i < 3; ++i)
      if (w.upright(cups_[i]) < kKnockedOver) return "knocked_over";
    for (int i = 0; i < 3; ++i)
      if (i != toy_cup_ && lifted(w, cups_[i])) return "wrong_choice";
    return "";
  }

  std::unique_ptr<Expert> expert() const override {
    return std::make_unique<PlanExpert>([](const World&, const TaskInstance& inst) {
      const auto& self = dynamic_cast<const ShellGameTask&>(inst);
      const std::string cup = "cup" + std::to_string(self.toy_cup_);
      std::vector<Phase> plan;
      append_pick(plan, cup, geometry(ObjectKind::Cup).grasp_height);
      // Hold the cup up (the episode ends on success).
      plan.push_back({[](const World& w) {
                        const Vec3 c = w.tcp();
                        return Vec3{c[0], c[1], kSafeHeight};
                      },
                      1.0f, 60, 60, 0.0, {}});
      return plan;
    });
  }

  // The episode's choice is the first cup lifted or knocked over once the robot is in control (the reveal's raised
  // cups are not a choice); a lift that is undone again, an overshoot, still chose that cup.
  void track(const World& w) override {
    for (int i = 0; i < 3 && chosen_cup_ < 0; ++i)
      if (lifted(w, cups_[i]) || w.upright(cups_[i]) < kKnockedOver) chosen_cup_ = i;
  }

  // Slots count 0 = left ... 2 = right in the agent view (slot i at y = (i - 1) * 15 cm).
  TaskFacts facts(const World& w) const override {
    const auto& final_slot = slot_of_cup_.back();
    int64_t aim = 0;
    double nearest = 1e9;
    for (int i = 0; i < 3; ++i)
      if (const double d = dist_xy(w.pos(cups_[i]), w.tcp()); d < nearest) nearest = d, aim = final_slot[i];
    return {{"answer", final_slot[toy_cup_]},
            {"choice", chosen_cup_ < 0 ? -1 : final_slot[chosen_cup_]},
            {"aim", aim},
            {"swaps", static_cast<int64_t>(swaps_.size())},
            {"start", toy_cup_}};
  }

 private:
  static bool lifted(const World& w, int cup) {
    return w.pos(cup)[2] > kLiftedHeight && w.upright(cup) >= kKnockedOver;
  }

  std::array<Vec3, 3> slots_{};
  std::array<int, 3> cups_{};
  int toy_ = -1, toy_cup_ = 0, chosen_cup_ = -1;
  std::vector<std::array<int, 2>> swaps_;
  std::vector<std::array<int, 3>> slot_of_cup_;
};

}  // namespace

std::unique_ptr<TaskInstance> make_place_task(PlaceFamily family) { return std::make_unique<PlaceTask>(std::move(family)); }
std::unique_ptr<TaskInstance> make_basket_task(const std::string& name, bool move_empty_basket) {
  return std::make_unique<BasketTask>(name, move_empty_basket);
}
std::unique_ptr<TaskInstance> make_shell_game_task() { return std::make_unique<ShellGameTask>(); }

}  // namespace mvam::sim

namespace mvam::sim {

double uniform(std::mt19937_64& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }

double jitter(std::mt19937_64& rng, double nominal) { return uniform(rng, nominal - kLayoutJitter, nominal + kLayoutJitter); }

std::vector<Vec3> plate_row(std::mt19937_64& rng, int n, double spacing) {
  const double cx = jitter(rng, -0.01), cy = jitter(rng, 0.0);
  std::vector<Vec3> out;
  for (int i = 0; i < n; ++i)
    out.push_back({cx + uniform(rng, -0.01, 0.01), cy + (i - (n - 1) / 2.0) * spacing + uniform(rng, -0.01, 0.01), 0.0});
  return out;
}

std::unique_ptr<TaskInstance> make_repeat_task(const std::string& name, const std::string& instruction, ObjectKind kind,
                                               int repeats, int max_steps, int reference_steps_20hz) {
  PlaceFamily f;
  f.name = name;
  f.instruction = instruction;
  f.origin = "LIBERO-Mem";
  f.max_steps = max_steps;
  f.reference_steps_20hz = reference_steps_20hz;
  const bool bowl = kind == ObjectKind::Bowl;
  f.objects = {{bowl ? "bowl" : "bottle", kind, bowl ? std::array<float, 4>{0.8f, 0.3f, 0.25f, 1} : std::array<float, 4>{0.3f, 0.65f, 0.35f, 1}}};
  f.num_plates = 1;
  for (int i = 0; i < repeats; ++i)
    f.subgoals.push_back(std::string(bowl ? "bowl" : "bottle") + " back on the plate (" + std::to_string(i + 1) + "/" +
                         std::to_string(repeats) + ")");
  f.layout = [repeats](std::mt19937_64& rng) {
    PlaceFamily::Layout l;
    l.plates = {{jitter(rng, -0.01), jitter(rng, 0.0), 0.0}};
    l.start_plate = {0};
    l.start_pos = {{l.plates[0][0] + uniform(rng, -0.008, 0.008), l.plates[0][1] + uniform(rng, -0.008, 0.008), 0}};
    // Lifted long enough to count as having left the plate (N_false) before it is set down again.
    for (int i = 0; i < repeats; ++i) l.moves.push_back({0, 0, 5});
    return l;
  };
  return make_place_task(std::move(f));
}

std::unique_ptr<TaskInstance> make_toy_pickup_task(const std::string& name, const std::string& instruction, int repeats,
                                                   int max_steps) {
  PlaceFamily f;
  f.name = name;
  f.instruction = instruction;
  f.origin = "real-robot";
  f.max_steps = max_steps;
  f.objects = {{"toy", ObjectKind::Toy, {0.95f, 0.8f, 0.1f, 1}}};
  f.num_plates = 0;
  for (int i = 0; i < repeats; ++i)
    f.subgoals.push_back("toy picked up and put down (" + std::to_string(i + 1) + "/" + std::to_string(repeats) + ")");
  f.layout = [repeats](std::mt19937_64& rng) {
    PlaceFamily::Layout l;
    l.start_plate = {-1};
    l.start_pos = {{jitter(rng, 0.0), jitter(rng, 0.0), 0}};
    for (int i = 0; i < repeats; ++i) l.moves.push_back({0, -2, 5});
    return l;
  };
  return make_place_task(std::move(f));
}

}  // namespace mvam::sim
