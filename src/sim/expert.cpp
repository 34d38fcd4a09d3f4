// Scripted experts: plans of reach / grasp / lift / carry / release phases driven from the true state.
#include "memoryvam/sim/expert.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>

#include "memoryvam/core/error.h"
#include "task_instance.h"

namespace mvam::sim {

namespace {
constexpr int kGripSteps = 5;  // steps to close or open the fingers fully (0.5 s)
}

Action PlanExpert::act(const Env& env) {
  World w{env.model(), const_cast<mjData*>(env.data())};
  // A new episode: plan from the state reset() produced.
  if (env.episode_id() != episode_) {
    episode_ = env.episode_id();
    plan_ = planner_(w, env.instance());
    index_ = 0;
    steps_in_phase_ = 0;
  }
  Action a{0, 0, 0, 0, 0, 0, -1};
  if (env.scripted_phase()) return a;
  // Advance past finished phases (a phase may finish on arrival).
  const Vec3 tcp = w.tcp();
  while (index_ < plan_.size()) {
    const Phase& p = plan_[index_];
    const Vec3 goal = p.target(w);
    const double err = std::sqrt((goal[0] - tcp[0]) * (goal[0] - tcp[0]) + (goal[1] - tcp[1]) * (goal[1] - tcp[1]) +
                                 (goal[2] - tcp[2]) * (goal[2] - tcp[2]));
    const bool reached = err < p.tol || (p.until && p.until(w));
    if (steps_in_phase_ >= p.max_steps || (steps_in_phase_ >= p.min_steps && reached)) {
      ++index_;
      steps_in_phase_ = 0;
      continue;
    }
    break;
  }
  if (index_ >= plan_.size()) return a;
  const Phase& p = plan_[index_];
  const Vec3 goal = p.target(w);
  for (int i = 0; i < 3; ++i) a[i] = static_cast<float>(std::clamp((goal[i] - tcp[i]) / kMaxStepPos, -1.0, 1.0));
  a[6] = p.grip;
  ++steps_in_phase_;
  return a;
}

void append_pick(std::vector<Phase>& plan, const std::string& body, double grasp_height) {
  auto above = [body](const World& w) {
    const Vec3 p = w.pos(body);
    return Vec3{p[0], p[1], kSafeHeight};
  };
  auto grasp = [body, grasp_height](const World& w) {
    const Vec3 p = w.pos(body);
    return Vec3{p[0], p[1], p[2] + grasp_height};
  };
  plan.push_back({above, -1.0f, 0, 30, 0.01, {}});
  plan.push_back({grasp, -1.0f, 0, 15, 0.005, {}});
  // Close in place: hold the position reached when closing starts.
  plan.push_back({[grasp](const World& w) { return grasp(w); }, 1.0f, kGripSteps, kGripSteps, 0.0, {}});
  plan.push_back({[body](const World& w) {
                    const Vec3 c = w.tcp();
                    return Vec3{c[0], c[1], kSafeHeight};
                  },
                  1.0f, 0, 15, 0.01, {}});
}

void append_place(std::vector<Phase>& plan, std::function<Vec3(const World&)> xy, double surface_z,
                  double grasp_height, const std::string& body, int hold_before, double release_above) {
  if (hold_before > 0)
    plan.push_back({[](const World& w) {
                      const Vec3 c = w.tcp();
                      return Vec3{c[0], c[1], kSafeHeight};
                    },
                    1.0f, hold_before, hold_before, 0.0, {}});
  plan.push_back({[xy](const World& w) {
                    const Vec3 p = xy(w);
                    return Vec3{p[0], p[1], kSafeHeight};
                  },
                  1.0f, 0, 30, 0.006, {}});
  // Lower until the object's bottom is just above the surface.
  const double release_z = surface_z + release_above;
  plan.push_back({[xy, release_z, grasp_height](const World& w) {
                    const Vec3 p = xy(w);
                    return Vec3{p[0], p[1], release_z + grasp_height + 0.002};
                  },
                  1.0f, 0, 15, 0.004,
                  [body, release_z](const World& w) { return w.pos(body)[2] < release_z + 0.003; }});
  plan.push_back({[](const World& w) { return w.tcp(); }, -1.0f, kGripSteps, kGripSteps, 0.0, {}});
  plan.push_back({[](const World& w) {
                    const Vec3 c = w.tcp();
                    return Vec3{c[0], c[1], kSafeHeight};
                  },
                  -1.0f, 0, 15, 0.01, {}});
}

void append_home(std::vector<Phase>& plan) {
  plan.push_back({[](const World&) { return kHomeTcp; }, -1.0f, 0, 40, 0.01, {}});
}

std::unique_ptr<Expert> make_expert(const std::string& task) { return make_task_instance(task)->expert(); }

}  // namespace mvam::sim
