// Env behaviour: headless GL, determinism, action semantics, observation layout and rule outcomes in the scene.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"
#include "memoryvam/sim/gl_context.h"

namespace mvam::sim {
namespace {

EnvOptions no_render() {
  EnvOptions o;
  o.render_agentview = o.render_eye_in_hand = false;
  return o;
}

TEST(SimEnv, HeadlessGlProbe) {
  const GlInfo gl = probe_gl();
  ASSERT_TRUE(gl.ok) << gl.error;
  EXPECT_TRUE(gl.backend == "egl" || gl.backend == "osmesa");
  EXPECT_FALSE(gl.renderer.empty());
  EXPECT_FALSE(mujoco_version().empty());
}

// A suite of its own, so CTest runs it in a process of its own: after MuJoCo 2.2.2 has failed to load GL through
// OSMesa, its GL loader's state makes every later EGL context in the same process fail too (seen when SimEnv ran in
// one process).
TEST(SimOsmesa, BackendRendersOrFailsWithAnError) {
  // MuJoCo 2.2.2 may be unable to load GL through OSMesa; that must be an exception with a fix, not an exit.
  try {
    Env env("bowl_plate", {.resolution = 32, .gl_backend = "osmesa"});
    EXPECT_EQ(env.reset(0).agentview_rgb.size(), 32u * 32u * 3u);
  } catch (const mvam::Error& e) {
    EXPECT_NE(std::string(e.what()).find("libegl-mesa0"), std::string::npos) << e.what();
  }
  EXPECT_THROW(Env("bowl_plate", {.gl_backend = "vulkan"}), mvam::Error);
}

TEST(SimEnv, RegistryHasFifteenTasksWithScaledHorizons) {
  const auto& reg = task_registry();
  ASSERT_EQ(reg.size(), 15u);
  int libero = 0;
  for (const auto& t : reg) {
    EXPECT_EQ(static_cast<int>(t.subgoals.size()), t.goal_length) << t.name;
    EXPECT_FALSE(t.instruction.empty()) << t.name;
    if (t.origin == "LIBERO-Mem") {
      ++libero;
      // LIBERO-Mem's horizons at 20 Hz halved for 10 Hz (rounded up).
      EXPECT_EQ(t.max_steps, (t.reference_steps_20hz + 1) / 2) << t.name;
    }
  }
  EXPECT_EQ(libero, 10);
  EXPECT_EQ(find_task("bowl_x7").goal_length, 7);
  EXPECT_EQ(find_task("rot3").goal_length, 4);
  EXPECT_THROW(find_task("no_such_task"), std::exception);
  EXPECT_THROW(Env("no_such_task"), std::exception);
}

TEST(SimEnv, SameSeedSameEpisodeDifferentSeedDifferentLayout) {
  Env a("swap2", {.resolution = 48}), b("swap2", {.resolution = 48});
  const Observation oa = a.reset(11), ob = b.reset(11);
  EXPECT_EQ(oa.agentview_rgb, ob.agentview_rgb);
  for (int i = 0; i < 10; ++i) {
    const Action act{0.3f, -0.2f, -0.4f, 0, 0, 0.1f, i < 5 ? -1.0f : 1.0f};
    const StepResult ra = a.step(act), rb = b.step(act);
    EXPECT_EQ(ra.obs.agentview_rgb, rb.obs.agentview_rgb);
    EXPECT_EQ(ra.obs.ee_pos, rb.obs.ee_pos);
  }
  Env c("swap2", no_render());
  c.reset(11);
  const auto p11 = c.body_pos("plate0");
  c.reset(12);
  EXPECT_NE(p11, c.body_pos("plate0"));
}

TEST(SimEnv, InitialStatesPerturbFixedLayoutsByAtMostTwoCentimetres) {
  // LIBERO-like initial states (docs/benchmark.md): positions stay within ±2 cm of the task's nominal layout,
  // the discrete choice (place_return's side) still varies, and the positions do vary across seeds.
  auto expect_near_nominal = [](const std::string& task, const std::string& body, double x0, double y0) {
    Env env(task, no_render());
    double lo_x = 1, hi_x = -1;
    for (uint64_t seed = 0; seed < 40; ++seed) {
      env.reset(seed);
      const auto p = env.body_pos(body);
      EXPECT_NEAR(p[0], x0, 0.02 + 1e-6) << task << " " << body << " seed " << seed;
      EXPECT_NEAR(p[1], y0, 0.02 + 1e-6) << task << " " << body << " seed " << seed;
      lo_x = std::min(lo_x, p[0]);
      hi_x = std::max(hi_x, p[0]);
    }
    EXPECT_GT(hi_x - lo_x, 0.02) << task << " " << body << ": the perturbation should span most of ±2 cm";
  };
  expect_near_nominal("bowl_x3", "plate0", -0.01, 0.0);
  expect_near_nominal("toy_pickup_x1", "toy", 0.0, 0.0);
  Env env("place_return", no_render());
  int left = 0;
  for (uint64_t seed = 0; seed < 40; ++seed) {
    env.reset(seed);
    const auto plate = env.body_pos("plate0"), toy = env.body_pos("toy");
    EXPECT_NEAR(std::abs(plate[1]), 0.13, 0.02 + 1e-6);
    EXPECT_NEAR(std::abs(toy[1]), 0.12, 0.02 + 1e-6);
    EXPECT_LT(plate[1] * toy[1], 0) << "plate and toy on opposite sides, seed " << seed;
    left += plate[1] < 0;
  }
  EXPECT_GT(left, 5);
  EXPECT_LT(left, 35);
}

TEST(SimEnv, ActionsMoveTheGripperByTheDocumentedScale) {
  Env env("toy_pickup_x1", no_render());
  const Observation o = env.reset(3);
  EXPECT_NEAR(o.ee_ori[0], 0.0, 1e-3);
  EXPECT_NEAR(o.gripper_states[0], 0.06, 2e-3);
  // Five steps of full +x: 5 * 0.05 m, less the weld's small lag.
  StepResult r;
  for (int i = 0; i < 5; ++i) r = env.step({1, 0, 0, 0, 0, 0, -1});
  EXPECT_NEAR(r.obs.ee_pos[0] - o.ee_pos[0], 0.25, 0.01);
  EXPECT_NEAR(r.obs.ee_pos[2], o.ee_pos[2], 0.01);
  // Out-of-range actions are clipped to [-1, 1].
  const double z0 = r.obs.ee_pos[2];
  r = env.step({0, 0, -5, 0, 0, 0, -1});
  for (int i = 0; i < 2; ++i) r = env.step({0, 0, 0, 0, 0, 0, -1});  // let the weld catch up with the target
  EXPECT_NEAR(r.obs.ee_pos[2] - z0, -0.05, 0.003);
  // A yaw command rotates the hand about z: ee_ori is a rotation vector.
  for (int i = 0; i < 3; ++i) r = env.step({0, 0, 0, 0, 0, 1, -1});
  EXPECT_NEAR(r.obs.ee_ori[2], 0.6, 0.03);
  EXPECT_NEAR(r.obs.ee_ori[0], 0.0, 0.02);
  // Closing the empty gripper brings both fingers to the centre.
  for (int i = 0; i < 5; ++i) r = env.step({0, 0, 0, 0, 0, 0, 1});
  EXPECT_LT(r.obs.gripper_states[0], 0.003);
  EXPECT_LT(r.obs.gripper_states[1], 0.003);
  EXPECT_EQ(r.obs.joint_states.size(), 7u);
  // joint_states = the hand's free joint; its origin (the palm) sits 9 cm above the tool centre point.
  EXPECT_NEAR(r.obs.joint_states[2] - 0.09, r.obs.ee_pos[2], 0.005);
}

TEST(SimEnv, ImagesAreUprightAndSized) {
  Env env("bowl_plate", {.resolution = 64});
  const Observation o = env.reset(0);
  ASSERT_EQ(o.agentview_rgb.size(), 64u * 64u * 3u);
  // The camera looks down at the table: the bottom row is table (brown, r > b), the top row is the dark
  // background beyond the table's far edge.
  auto row_mean = [&](int r, int c) {
    double s = 0;
    for (int x = 0; x < 64; ++x) s += o.agentview_rgb[(r * 64 + x) * 3 + c];
    return s / 64;
  };
  EXPECT_GT(row_mean(63, 0), row_mean(63, 2) + 30);
  EXPECT_GT(row_mean(63, 0), row_mean(0, 0) + 60);
}

TEST(SimRules, ObjectThatNeverLeavesDoesNotCountInTheScene) {
  // bowl_plate: the bowl starts on the plate; an idle robot must not score.
  Env env("bowl_plate", no_render());
  env.reset(5);
  StepResult r;
  do r = env.step({0, 0, 0, 0, 0, 0, -1});
  while (!r.done);
  EXPECT_EQ(env.t(), find_task("bowl_plate").max_steps);
  EXPECT_EQ(r.subgoals_done, 0);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.end_reason, "t_max");
  EXPECT_EQ(r.reward, 0.0);
  EXPECT_THROW(env.step({0, 0, 0, 0, 0, 0, 0}), std::exception);
}

TEST(SimRules, LiftingAgainAfterTheLastPlacementIsAnOvershoot) {
  EnvOptions o = no_render();
  o.success_hold_steps = -1;
  Env env("bowl_plate", o);
  env.reset(2);
  auto expert = make_expert("bowl_plate");
  StepResult r;
  do r = env.step(expert->act(env));
  while (r.subgoals_done < 1 && !r.done);
  ASSERT_TRUE(r.success) << r.end_reason;
  // A second expert plans a fresh pick of the bowl: lifting it after the final subgoal fails the episode.
  auto again = make_expert("bowl_plate");
  for (int i = 0; i < 60 && !r.done; ++i) r = env.step(again->act(env));
  EXPECT_TRUE(r.done);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.end_reason, "overshoot");
  EXPECT_EQ(r.subgoals_done, 1);
}

// Drives the tool centre point toward `goal` with a proportional controller for `steps` steps.
StepResult drive(Env& env, std::array<double, 3> goal, float grip, int steps) {
  StepResult r;
  for (int i = 0; i < steps && !env.done(); ++i) {
    const auto p = env.observe().ee_pos;
    Action a{0, 0, 0, 0, 0, 0, grip};
    for (int k = 0; k < 3; ++k) a[k] = static_cast<float>(std::clamp((goal[k] - p[k]) / kMaxStepPos, -1.0, 1.0));
    r = env.step(a);
  }
  return r;
}

// The shell game's slots by the y of what stands in them: 0 = left (y = -15 cm) ... 2 = right (y = +15 cm).
int64_t slot_at(const std::array<double, 3>& p) { return p[1] < -0.075 ? 0 : p[1] > 0.075 ? 2 : 1; }

TEST(SimRules, ShellGameLiftingTheWrongCupFails) {
  Env env("shell_game", no_render());
  env.reset(4);
  while (env.scripted_phase()) env.step({0, 0, 0, 0, 0, 0, -1});
  // The wrong cup: the one farthest from the toy.
  const auto toy = env.body_pos("toy");
  int wrong = 0;
  double best = -1;
  for (int i = 0; i < 3; ++i) {
    const auto c = env.body_pos("cup" + std::to_string(i));
    const double d = std::hypot(c[0] - toy[0], c[1] - toy[1]);
    if (d > best) best = d, wrong = i;
  }
  const auto c = env.body_pos("cup" + std::to_string(wrong));
  drive(env, {c[0], c[1], 0.15}, -1, 12);
  drive(env, {c[0], c[1], 0.055}, -1, 10);
  drive(env, {c[0], c[1], 0.055}, 1, 5);
  const StepResult r = drive(env, {c[0], c[1], 0.15}, 1, 10);
  EXPECT_TRUE(r.done);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.end_reason, "wrong_choice");
  // The facts name the lifted cup's slot as the choice, the toy's as the answer.
  const TaskFacts f = env.task_facts();
  EXPECT_EQ(f.at("choice"), slot_at(c));
  EXPECT_EQ(f.at("aim"), slot_at(c));
  EXPECT_EQ(f.at("answer"), slot_at(toy));
  EXPECT_NE(f.at("choice"), f.at("answer"));
}

// A cup knocked onto its side shows what is under it: the episode fails as knocked_over, whether it is the toy's cup
// or another (a tipped empty cup once counted as a lifted one, and a tipped toy cup as nothing).
TEST(SimRules, ShellGameKnockingACupOverFails) {
  for (const bool toy_cup : {true, false}) {
    Env env("shell_game", no_render());
    env.reset(1000000);
    while (env.scripted_phase()) env.step({0, 0, 0, 0, 0, 0, -1});
    const auto toy = env.body_pos("toy");
    int pick = 0;
    for (int i = 0; i < 3; ++i) {
      const auto c = env.body_pos("cup" + std::to_string(i));
      if ((std::hypot(c[0] - toy[0], c[1] - toy[1]) < 0.02) == toy_cup) pick = i;
    }
    // Open fingers come down beside the cup and sweep through it at mid height along the fingers' axis, 1 cm a step.
    const auto c = env.body_pos("cup" + std::to_string(pick));
    drive(env, {c[0], c[1] + 0.09, 0.15}, -1, 12);
    StepResult r = drive(env, {c[0], c[1] + 0.09, 0.05}, -1, 10);
    for (int k = 1; k <= 15 && !r.done; ++k) r = drive(env, {c[0], c[1] + 0.09 - 0.01 * k, 0.05}, -1, 1);
    if (!r.done) r = drive(env, {c[0], c[1] - 0.06, 0.05}, -1, 10);  // the cup settles
    EXPECT_TRUE(r.done) << "toy cup " << toy_cup;
    EXPECT_FALSE(r.success) << "toy cup " << toy_cup;
    EXPECT_EQ(r.end_reason, "knocked_over") << "toy cup " << toy_cup;
    // A knocked-over cup is the episode's choice.
    const TaskFacts f = env.task_facts();
    EXPECT_EQ(f.at("choice"), slot_at(c)) << "toy cup " << toy_cup;
    EXPECT_EQ(f.at("answer"), slot_at(toy)) << "toy cup " << toy_cup;
  }
}

// The expert lifts the toy's cup: its choice is the answer, and the answer follows the toy through the swaps.
// Before the episode's end nothing is chosen; tasks without a choice have no facts.
TEST(SimTaskFacts, ShellGameExpertChoosesTheAnswer) {
  Env env("shell_game", no_render());
  EXPECT_TRUE(env.task_facts().empty());
  for (uint64_t seed = 0; seed < 6; ++seed) {
    env.reset(seed);
    auto expert = make_expert("shell_game");
    TaskFacts f = env.task_facts();
    EXPECT_EQ(f.at("choice"), -1);
    EXPECT_GE(f.at("start"), 0);
    EXPECT_LE(f.at("start"), 2);
    EXPECT_GE(f.at("swaps"), 1);
    EXPECT_LE(f.at("swaps"), 3);
    StepResult r;
    while (!r.done) r = env.step(expert->act(env));
    ASSERT_TRUE(r.success) << "seed " << seed;
    f = env.task_facts();
    EXPECT_EQ(f.at("answer"), slot_at(env.body_pos("toy"))) << "seed " << seed;
    EXPECT_EQ(f.at("choice"), f.at("answer")) << "seed " << seed;
    EXPECT_EQ(f.at("aim"), f.at("answer")) << "seed " << seed;
  }
  Env bowl("bowl_x3", no_render());
  bowl.reset(0);
  EXPECT_TRUE(bowl.task_facts().empty());
}

// The choice is the first cup lifted, and stays so when it is put down again (an overshoot) and no cup is up at the end.
TEST(SimTaskFacts, ShellGameChoiceOutlastsTheLift) {
  EnvOptions o = no_render();
  o.success_hold_steps = -1;  // run on after the lift, as under the policy's own stop
  Env env("shell_game", o);
  env.reset(4);
  while (env.scripted_phase()) env.step({0, 0, 0, 0, 0, 0, -1});
  const auto toy = env.body_pos("toy");
  drive(env, {toy[0], toy[1], 0.15}, -1, 12);
  drive(env, {toy[0], toy[1], 0.055}, -1, 10);
  drive(env, {toy[0], toy[1], 0.055}, 1, 5);
  StepResult r = drive(env, {toy[0], toy[1], 0.15}, 1, 10);
  ASSERT_TRUE(r.success);
  ASSERT_FALSE(r.done);
  r = drive(env, {toy[0], toy[1], 0.056}, 1, 12);  // set it down over the toy and let go
  for (int k = 0; k < 10 && !r.done; ++k) r = drive(env, {toy[0], toy[1], 0.15}, -1, 1);
  EXPECT_EQ(r.end_reason, "overshoot");
  const TaskFacts f = env.task_facts();
  EXPECT_EQ(f.at("choice"), slot_at(toy));
  EXPECT_EQ(f.at("choice"), f.at("answer"));
}

}  // namespace
}  // namespace mvam::sim

namespace mvam::sim {
namespace {

TEST(SimEnv, OptionsFromPresetSection) {
  auto cfg = core::Config::from_string(
      "[sim]\ncontrol_hz = 10.0\nresolution = 48\nshadows = true\nsuccess_hold_steps = -1\n", "test");
  const EnvOptions o = env_options_from_config(cfg);
  EXPECT_EQ(o.resolution, 48);
  EXPECT_TRUE(o.shadows);
  EXPECT_EQ(o.success_hold_steps, -1);
  EXPECT_THROW(env_options_from_config(core::Config::from_string("[sim]\ncontrol_hz = 20.0\n", "test")), Error);
  EXPECT_THROW(env_options_from_config(core::Config::from_string("[sim]\nresolution = 4\n", "test")), Error);
  for (const char* preset : {"tiny", "small", "paper"})
    EXPECT_NO_THROW(env_options_from_config(core::Config::load_preset(preset))) << preset;
}

}  // namespace
}  // namespace mvam::sim
