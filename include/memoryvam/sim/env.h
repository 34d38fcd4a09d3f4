#pragma once
// The simulator: one task's tabletop scene, stepped with LIBERO-style 7-D actions at kControlHz.
//
//   mvam::sim::Env env("bowl_x3", {.resolution = 128});
//   auto expert = mvam::sim::make_expert("bowl_x3");
//   mvam::sim::Observation obs = env.reset(/*seed=*/7);
//   for (;;) {
//     mvam::sim::StepResult r = env.step(expert->act(env));
//     if (r.done) break;                // r.success, r.subgoals_done / r.subgoals_total, r.end_reason
//   }
//
// Action a [7] = [dpos(3), drot(3), grip], each clipped to [-1, 1]:
//   dpos * kMaxStepPos (0.05 m) moves the gripper's target position (world frame),
//   drot * kMaxStepRot (0.2 rad) rotates its target orientation (world-frame rotation vector),
//   grip: -1 open ... +1 closed (continuous; the finger targets interpolate linearly).
// The gripper is a floating parallel-jaw hand welded to a mocap target (no arm); objects are held by friction only.
// The immutable scene (mjModel) is compiled once per Env; reset() only rewrites the per-episode mjData.
#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "memoryvam/sim/task.h"

struct mjModel_;
struct mjData_;

namespace mvam::core {
class Config;
}

namespace mvam::sim {

using Action = std::array<float, 7>;

inline constexpr double kMaxStepPos = 0.05;  ///< metres per step at |dpos| = 1
inline constexpr double kMaxStepRot = 0.2;   ///< radians per step at |drot| = 1

struct EnvOptions {
  int resolution = 128;            ///< square render size (pixels) of both cameras
  bool render_agentview = true;    ///< fill Observation::agentview_rgb
  bool render_eye_in_hand = true;  ///< fill Observation::eye_in_hand_rgb
  bool shadows = false;            ///< shadow maps cost ~3x per frame
  /// Once every subgoal is satisfied, end the episode (end_reason "success") after this many further steps without
  /// overshoot; -1 keeps running until t_max or overshoot (use with a policy's own stop signal, e.g. the Cue Gate).
  int success_hold_steps = 5;
  int max_steps = 0;               ///< 0 = the task's horizon
  std::string gl_backend;          ///< "", "egl" or "osmesa"
};

/// EnvOptions from a preset's [sim] section (sim.resolution, sim.shadows, sim.success_hold_steps, sim.gl_backend;
/// missing keys keep the defaults). sim.control_hz, when present, must equal kControlHz (the rate is fixed).
EnvOptions env_options_from_config(const core::Config& cfg);

/// One observation, LIBERO layout.
struct Observation {
  int width = 0, height = 0;
  std::vector<uint8_t> agentview_rgb;    ///< [H, W, 3] uint8, upright (row 0 = top); empty if not rendered
  std::vector<uint8_t> eye_in_hand_rgb;  ///< [H, W, 3] uint8, upright
  std::array<double, 3> ee_pos{};        ///< tool centre point between the fingertips, world frame (m)
  /// Gripper orientation as a rotation vector (axis * angle, rad) relative to its home orientation (pointing down);
  /// zero at reset.
  std::array<double, 3> ee_ori{};
  std::array<double, 2> gripper_states{};  ///< opening of the left and right finger from the centre (m, 0..0.06)
  /// Gripper equivalent of LIBERO's joint states (no arm): [x, y, z, qw, qx, qy, qz] of the hand's free joint.
  std::vector<double> joint_states;
};

struct StepResult {
  Observation obs;
  double reward = 0.0;  ///< sparse: 1 on the step the episode ends in success, else 0
  bool done = false;
  bool success = false;  ///< every subgoal satisfied and no failure (so far)
  int subgoals_done = 0, subgoals_total = 0;
  std::string end_reason;  ///< "" (running), "success", "t_max", "overshoot", "wrong_choice"
};

/// Task-specific facts about an episode's state, for analysis only (the policy never sees them), e.g. the shell
/// game's {"answer": slot of the toy, "choice": slot of the first cup lifted or knocked over (-1: none yet), "aim":
/// slot of the cup nearest the gripper now, "swaps": 1-3, "start": the toy's first slot}; slots count 0 = left ...
/// 2 = right in the agent view. Tasks with a choice report "answer" and "choice" (docs/benchmark.md lists every
/// task's keys).
using TaskFacts = std::map<std::string, int64_t>;

/// MuJoCo's library version as the loaded library reports it, e.g. "2.2.2" (for `memoryvam doctor`).
std::string mujoco_version();

struct TaskInstance;  // per-task scene and rules (src/sim)

class Env {
 public:
  /// Builds `task`'s scene; throws mvam::Error for an unknown task, a bad option or no headless GL.
  explicit Env(const std::string& task, EnvOptions options = {});
  ~Env();
  Env(Env&&) noexcept;
  Env& operator=(Env&&) noexcept;

  /// Starts a new episode whose initial state (placements, choices) is a pure function of `seed`.
  Observation reset(uint64_t seed);
  /// Applies one action for 1 / kControlHz s. Throws if called before reset() or after done.
  StepResult step(const Action& action);
  /// Renders the current state (as reset/step do).
  Observation observe();

  const TaskSpec& task() const;
  const EnvOptions& options() const;
  int t() const;                 ///< control steps taken in this episode
  int max_steps() const;
  uint64_t seed() const;         ///< seed of the current episode
  uint64_t episode_id() const;   ///< increments at every reset
  bool done() const;
  int subgoals_done() const;
  /// True while the scene itself is moving things (shell game shuffle); actions are ignored then.
  bool scripted_phase() const;
  /// The task's facts about the current state (TaskFacts; empty for tasks without any, and before reset()).
  TaskFacts task_facts() const;

  // Read-only state, for experts and tests.
  const mjModel_* model() const;
  const mjData_* data() const;
  const TaskInstance& instance() const;
  /// World position of a body by name (throws for an unknown name).
  std::array<double, 3> body_pos(const std::string& body) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvam::sim
