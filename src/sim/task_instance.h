#pragma once
// Private: what a task folder provides (src/sim/tasks/<name>/task.cpp) and the families they are built from.
#include <cstdint>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"
#include "memoryvam/sim/task.h"
#include "scene.h"

namespace mvam::sim {

/// One task: scene, per-episode randomisation, subgoal predicates, scripted scene motion and its expert's plan.
/// A TaskInstance is owned by one Env and may keep per-episode facts (which basket is nearest, the swap list).
struct TaskInstance {
  TaskSpec spec;
  SceneSpec scene;

  virtual ~TaskInstance() = default;
  /// Places everything for a new episode (the world was just reset to the model's defaults).
  virtual void reset(World& w, std::mt19937_64& rng) = 0;
  /// Subgoal predicates now, one per subgoal.
  virtual std::vector<bool> predicates(const World& w) const = 0;
  /// A task-specific failure ("" when none), checked every step outside the scripted phase.
  virtual std::string failure(const World& w) const { return ""; }
  /// Number of leading control steps during which the scene moves things itself and actions are ignored.
  virtual int scripted_steps() const { return 0; }
  /// Sets the scripted kinematic state for control step t (0 <= t < scripted_steps()) at fraction f in [0, 1).
  virtual void scripted(World& w, int t, double f) {}
  /// The expert's plan for the episode just reset.
  virtual std::unique_ptr<Expert> expert() const = 0;
  /// Called after every step the robot is in control (when the rules run), so that a task can remember what the
  /// episode did (the shell game: the first cup lifted or knocked over, even if it was put down again).
  virtual void track(const World& w) {}
  /// What the episode chose and what the right answer was, now (Env::task_facts); empty for most tasks.
  virtual TaskFacts facts(const World& w) const { return {}; }
};

/// The registry's factories, one per task folder.
using TaskFactory = std::unique_ptr<TaskInstance> (*)();
struct TaskEntry {
  std::string name;
  TaskFactory make;
};
const std::vector<TaskEntry>& task_factories();
std::unique_ptr<TaskInstance> make_task_instance(const std::string& name);

// ---- Families (src/sim/task_families.cpp) ----

/// A move of one object onto a target: a plate, or back onto the table at the object's start spot.
struct Move {
  int object;     ///< index into SceneSpec::objects
  int plate;      ///< plate index, or -1 = the object's start spot on the table (within kSpotRadius)
  int hold = 0;   ///< extra steps the expert holds the object lifted (so that it has left long enough)
};
inline constexpr double kSpotRadius = 0.03;

/// Pick-and-place tasks: objects on plates (or on the table), a fixed move sequence decided per episode.
struct PlaceFamily {
  std::string name, instruction, origin;
  int max_steps = 0, reference_steps_20hz = 0;
  std::vector<ObjectSpec> objects;
  int num_plates = 0;
  /// Per episode: plate positions, which plate (or -1 = table) each object starts on, its start offset, and the
  /// move list. Called with the rng; must fill every field.
  struct Layout {
    std::vector<Vec3> plates;
    std::vector<int> start_plate;     ///< per object: plate index or -1 (table, at start_pos)
    std::vector<Vec3> start_pos;      ///< per object, world position of its bottom centre
    std::vector<Move> moves;
    std::vector<std::string> subgoal_names;
  };
  std::function<Layout(std::mt19937_64&)> layout;
  std::vector<std::string> subgoals;  ///< descriptions (fixed per task)
};
std::unique_ptr<TaskInstance> make_place_task(PlaceFamily family);

/// Initial states follow LIBERO's: a fixed nominal layout per task, each object perturbed within ±2 cm, plus the
/// task's discrete choices (plate side, empty plate, hiding cup, swaps). Wider ranges make the benchmark a
/// localisation problem that a laptop-sized policy cannot learn from 20-30 demonstrations (docs/results.md).
constexpr double kLayoutJitter = 0.02;

/// Helpers for layouts: a uniform number in [lo, hi].
double uniform(std::mt19937_64& rng, double lo, double hi);
/// A uniform number in [nominal - kLayoutJitter, nominal + kLayoutJitter].
double jitter(std::mt19937_64& rng, double nominal);
/// n plates in a left-to-right row (increasing y, which is image right in the agent view), `spacing` apart, with
/// jitter; the row's centre is randomised too.
std::vector<Vec3> plate_row(std::mt19937_64& rng, int n, double spacing);
/// One object that starts on one plate and is put back on it `repeats` times (bowl x k, bottle x k).
std::unique_ptr<TaskInstance> make_repeat_task(const std::string& name, const std::string& instruction, ObjectKind kind,
                                               int repeats, int max_steps, int reference_steps_20hz);
/// The toy on the table, picked up and put down again `repeats` times.
std::unique_ptr<TaskInstance> make_toy_pickup_task(const std::string& name, const std::string& instruction, int repeats,
                                                   int max_steps);

/// Cheese and two baskets: cheese into the nearest basket, then that basket (or the other, empty one) to the centre.
std::unique_ptr<TaskInstance> make_basket_task(const std::string& name, bool move_empty_basket);

/// Shell game: a toy under one of three cups, 1-3 scripted swaps, then lift the cup that hides the toy.
std::unique_ptr<TaskInstance> make_shell_game_task();

// ---- Expert plans (src/sim/expert.cpp) ----

/// One phase of a scripted plan: drive the tool centre point to target(world) with a gripper command until
/// reached (within tol) after at least min_steps, or max_steps pass, or until(world) holds.
struct Phase {
  std::function<Vec3(const World&)> target;
  float grip = -1.0f;
  int min_steps = 0;
  int max_steps = 40;
  double tol = 0.008;
  std::function<bool(const World&)> until;  ///< optional extra completion condition
};

/// Runs a list of phases; after the last one it holds still with the gripper open.
class PlanExpert : public Expert {
 public:
  using Planner = std::function<std::vector<Phase>(const World&, const TaskInstance&)>;
  explicit PlanExpert(Planner planner) : planner_(std::move(planner)) {}
  Action act(const Env& env) override;
  /// Index of the phase being executed (plan size when finished); for tests.
  size_t phase() const { return index_; }

 private:
  Planner planner_;
  std::vector<Phase> plan_;
  uint64_t episode_ = ~0ull;
  size_t index_ = 0;
  int steps_in_phase_ = 0;
};

/// Phases that pick the body `body` (grasped at `grasp_height` above its bottom).
void append_pick(std::vector<Phase>& plan, const std::string& body, double grasp_height);
/// Phases that carry the held object to above `xy(world)` and set it down with its bottom at `surface_z` (or release
/// it `release_above` higher, e.g. to drop it into a container whose walls the fingers must not touch).
void append_place(std::vector<Phase>& plan, std::function<Vec3(const World&)> xy, double surface_z,
                  double grasp_height, const std::string& body, int hold_before = 0, double release_above = 0.0);
/// A phase that returns to the home pose and stays.
void append_home(std::vector<Phase>& plan);

}  // namespace mvam::sim
