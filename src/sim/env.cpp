// The simulator loop: LIBERO-style actions -> mocap target -> 50 physics steps -> rules -> rendered observation.
#include "memoryvam/sim/env.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <optional>
#include <random>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/sim/gl_context.h"
#include "memoryvam/sim/success_rule.h"
#include "scene.h"
#include "task_instance.h"

namespace mvam::sim {

namespace {

constexpr int kSubsteps = kPhysicsStepsPerControl;
constexpr int kSettleSteps = 50;  // physics steps at reset (0.2 s) so that objects come to rest
constexpr double kMaxLead = 0.06;  // the target may lead the tool centre point by at most this (m): no wind-up
constexpr double kWorkspaceLo[3] = {-0.35, -0.42, 0.012};
constexpr double kWorkspaceHi[3] = {0.35, 0.42, 0.40};

struct ModelDeleter {
  void operator()(mjModel* m) const { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const { mj_deleteData(d); }
};

// q = q_a * q_b (w, x, y, z).
std::array<double, 4> quat_mul(const std::array<double, 4>& a, const std::array<double, 4>& b) {
  return {a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3], a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1], a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
}

std::array<double, 4> quat_from_rotvec(const std::array<double, 3>& r) {
  const double angle = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
  if (angle < 1e-12) return {1, 0, 0, 0};
  const double s = std::sin(angle / 2) / angle;
  return {std::cos(angle / 2), r[0] * s, r[1] * s, r[2] * s};
}

std::array<double, 3> rotvec_from_quat(std::array<double, 4> q) {
  if (q[0] < 0) for (auto& v : q) v = -v;
  const double s = std::sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (s < 1e-12) return {0, 0, 0};
  const double angle = 2 * std::atan2(s, q[0]);
  return {q[1] / s * angle, q[2] / s * angle, q[3] / s * angle};
}

// Rotates v by unit quaternion q.
Vec3 quat_rotate(const std::array<double, 4>& q, const Vec3& v) {
  mjtNum res[3], qq[4] = {q[0], q[1], q[2], q[3]}, vv[3] = {v[0], v[1], v[2]};
  mju_rotVecQuat(res, vv, qq);
  return {res[0], res[1], res[2]};
}

}  // namespace

struct Env::Impl {
  EnvOptions options;
  std::unique_ptr<TaskInstance> task;
  std::unique_ptr<mjModel, ModelDeleter> model;
  std::unique_ptr<mjData, DataDeleter> data;
  World world;
  std::optional<SuccessRule> rule;
  int t = 0;
  uint64_t seed = 0, episode = 0;
  bool has_reset = false, done = false;
  std::string end_reason;

  // Gripper target (tool centre point and orientation) and ids.
  Vec3 target{};
  std::array<double, 4> target_quat{1, 0, 0, 0};
  int hand_body = -1, hand_target_body = -1, hand_qpos = -1;
  int cam_agent = -1, cam_eye = -1;

  // Rendering (only when a camera is requested).
  std::optional<GlContext> gl;
  bool render_ready = false;
  mjvScene scene;
  mjvOption vis_option;
  mjrContext render_context;
  std::vector<uint8_t> pixels;

  ~Impl() {
    if (render_ready) {
      gl->make_current();
      mjr_freeContext(&render_context);
      mjv_freeScene(&scene);
    }
  }

  void build(const std::string& name) {
    if (options.resolution < 8 || options.resolution > 2048)
      throw Error("EnvOptions.resolution must be in [8, 2048], got " + std::to_string(options.resolution));
    task = make_task_instance(name);
    // Compile the generated MJCF through MuJoCo's virtual file system.
    const std::string xml = scene_xml(task->scene, std::max(options.resolution, 64));
    mjVFS vfs;
    mj_defaultVFS(&vfs);
    const std::string file = "membench_" + name + ".xml";
    if (mj_makeEmptyFileVFS(&vfs, file.c_str(), static_cast<int>(xml.size())) != 0)
      throw Error("sim: cannot allocate MuJoCo VFS file for task " + name);
    const int slot = mj_findFileVFS(&vfs, file.c_str());
    std::memcpy(vfs.filedata[slot], xml.data(), xml.size());
    char error[1000] = "";
    mjModel* m = mj_loadXML(file.c_str(), &vfs, error, sizeof(error));
    mj_deleteVFS(&vfs);
    if (!m) throw Error("sim: the scene of task " + name + " does not compile: " + error);
    model.reset(m);
    data.reset(mj_makeData(m));
    world = World{model.get(), data.get()};
    hand_body = world.body("hand");
    hand_target_body = world.body("hand_target");
    hand_qpos = m->jnt_qposadr[m->body_jntadr[hand_body]];
    cam_agent = mj_name2id(m, mjOBJ_CAMERA, "agentview");
    cam_eye = mj_name2id(m, mjOBJ_CAMERA, "eye_in_hand");
    if (options.render_agentview || options.render_eye_in_hand) setup_rendering();
  }

  void setup_rendering() {
    gl.emplace(options.gl_backend);
    gl->make_current();
    mjv_defaultOption(&vis_option);
    mjv_defaultScene(&scene);
    mjv_makeScene(model.get(), &scene, 1000);
    mjr_defaultContext(&render_context);
    // MuJoCo reports a GL it cannot load by calling mju_error, which exits the process: turn that into an Error.
    struct ErrorHook {
      void (*saved)(const char*) = mju_user_error;
      ErrorHook() { mju_user_error = [](const char* msg) { throw Error(msg); }; }
      ~ErrorHook() { mju_user_error = saved; }
    };
    try {
      ErrorHook hook;
      mjr_makeContext(model.get(), &render_context, mjFONTSCALE_50);
    } catch (const Error& e) {
      throw Error("sim: MuJoCo cannot render through the " + gl->backend() + " GL context (" + e.what() +
                  "); MuJoCo 2.2.2 loads GL through libGL, which needs EGL: apt-get install libegl-mesa0 "
                  "libgl1-mesa-dri, or use EnvOptions.gl_backend = \"egl\"");
    }
    mjr_setBuffer(mjFB_OFFSCREEN, &render_context);
    if (render_context.currentBuffer != mjFB_OFFSCREEN)
      throw Error("sim: MuJoCo's offscreen framebuffer is unavailable on this GL context (" + gl->backend() + ")");
    scene.flags[mjRND_SHADOW] = options.shadows ? 1 : 0;
    scene.flags[mjRND_SKYBOX] = 0;
    scene.flags[mjRND_REFLECTION] = 0;
    render_ready = true;
  }

  void render(int camera, std::vector<uint8_t>& out) {
    const int n = options.resolution;
    gl->make_current();
    mjr_setBuffer(mjFB_OFFSCREEN, &render_context);
    mjvCamera cam;
    mjv_defaultCamera(&cam);
    cam.type = mjCAMERA_FIXED;
    cam.fixedcamid = camera;
    mjv_updateScene(model.get(), data.get(), &vis_option, nullptr, &cam, mjCAT_ALL, &scene);
    const mjrRect viewport{0, 0, n, n};
    mjr_render(viewport, &scene, &render_context);
    pixels.resize(size_t(n) * n * 3);
    mjr_readPixels(pixels.data(), nullptr, viewport, &render_context);
    // MuJoCo's rows are bottom-up; observations are upright.
    out.resize(pixels.size());
    const size_t row = size_t(n) * 3;
    for (int r = 0; r < n; ++r) std::memcpy(out.data() + r * row, pixels.data() + (n - 1 - r) * row, row);
  }

  Observation observe() {
    Observation o;
    o.width = o.height = options.resolution;
    if (options.render_agentview) render(cam_agent, o.agentview_rgb);
    if (options.render_eye_in_hand) render(cam_eye, o.eye_in_hand_rgb);
    o.ee_pos = world.tcp();
    const mjtNum* q = data->xquat + 4 * hand_body;
    o.ee_ori = rotvec_from_quat({q[0], q[1], q[2], q[3]});
    o.gripper_states = world.fingers();
    o.joint_states.assign(data->qpos + hand_qpos, data->qpos + hand_qpos + 7);
    return o;
  }

  // Puts the hand (and its mocap target) at tool centre point `tcp` with orientation `quat`.
  void set_hand(const Vec3& tcp, const std::array<double, 4>& quat) {
    const Vec3 off = quat_rotate(quat, {0, 0, kTcpBelowPalm});
    const Vec3 palm = {tcp[0] + off[0], tcp[1] + off[1], tcp[2] + off[2]};
    const int k = model->body_mocapid[hand_target_body];
    for (int i = 0; i < 3; ++i) data->mocap_pos[3 * k + i] = palm[i];
    for (int i = 0; i < 4; ++i) data->mocap_quat[4 * k + i] = quat[i];
  }

  void set_grip(double grip) {
    const double opening = kFingerMax * (1.0 - grip) / 2.0;
    data->ctrl[0] = opening;
    data->ctrl[1] = opening;
  }

  Observation reset(uint64_t s) {
    seed = s;
    ++episode;
    t = 0;
    done = false;
    has_reset = true;
    end_reason.clear();
    mj_resetData(model.get(), data.get());
    std::mt19937_64 rng(s * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull);
    task->reset(world, rng);
    // The hand starts at home, open, pointing down.
    target = kHomeTcp;
    target_quat = {1, 0, 0, 0};
    set_hand(target, target_quat);
    const int k = model->body_mocapid[hand_target_body];
    mjtNum* hq = data->qpos + hand_qpos;
    for (int i = 0; i < 3; ++i) hq[i] = data->mocap_pos[3 * k + i];
    hq[3] = 1, hq[4] = hq[5] = hq[6] = 0;
    for (const char* f : {"finger_l", "finger_r"})
      data->qpos[model->jnt_qposadr[mj_name2id(model.get(), mjOBJ_JOINT, f)]] = kFingerMax;
    set_grip(-1.0);
    if (task->scripted_steps() > 0) {
      task->scripted(world, 0, 0.0);
      mj_forward(model.get(), data.get());
    } else {
      for (int i = 0; i < kSettleSteps; ++i) mj_step(model.get(), data.get());
    }
    rule.emplace(task->spec.goal_length);
    return observe();
  }

  StepResult step(const Action& raw) {
    if (!has_reset) throw Error("Env::step called before reset(); call env.reset(seed) first");
    if (done) throw Error("Env::step called after the episode ended (" + end_reason + "); call env.reset(seed)");
    Action a;
    for (int i = 0; i < 7; ++i) a[i] = std::isfinite(raw[i]) ? std::clamp(raw[i], -1.0f, 1.0f) : 0.0f;
    const bool scripted = t < task->scripted_steps();
    if (scripted) {
      // The scene moves things itself (kinematically); the robot waits and actions are ignored.
      task->scripted(world, t, 1.0);
      mj_forward(model.get(), data.get());
    } else {
      // New target: previous target plus the scaled delta, kept close to the real tool centre point.
      const Vec3 tcp = world.tcp();
      const Vec3 previous = target;
      for (int i = 0; i < 3; ++i) {
        double v = target[i] + a[i] * kMaxStepPos;
        v = std::clamp(v, tcp[i] - kMaxLead, tcp[i] + kMaxLead);
        target[i] = std::clamp(v, kWorkspaceLo[i], kWorkspaceHi[i]);
      }
      const auto dq = quat_from_rotvec({a[3] * kMaxStepRot, a[4] * kMaxStepRot, a[5] * kMaxStepRot});
      target_quat = quat_mul(dq, target_quat);
      mjtNum qn[4] = {target_quat[0], target_quat[1], target_quat[2], target_quat[3]};
      mju_normalize4(qn);
      target_quat = {qn[0], qn[1], qn[2], qn[3]};
      set_grip(a[6]);
      // Interpolate the mocap target over the control period so held objects see no jerk.
      for (int k = 0; k < kSubsteps; ++k) {
        const double f = double(k + 1) / kSubsteps;
        set_hand({previous[0] + (target[0] - previous[0]) * f, previous[1] + (target[1] - previous[1]) * f,
                  previous[2] + (target[2] - previous[2]) * f},
                 target_quat);
        mj_step(model.get(), data.get());
      }
      mj_forward(model.get(), data.get());
    }
    ++t;
    StepResult r;
    // Rules run only once the robot is in control.
    if (t > task->scripted_steps()) {
      rule->update(task->predicates(world));
      task->track(world);
      const std::string why = task->failure(world);
      if (!why.empty()) rule->fail(why);
    }
    r.subgoals_done = rule->satisfied();
    r.subgoals_total = rule->goal_length();
    r.success = rule->complete() && !rule->failed();
    const int horizon = options.max_steps > 0 ? options.max_steps : task->spec.max_steps;
    if (rule->failed()) {
      done = true;
      end_reason = rule->failure();
    } else if (r.success && options.success_hold_steps >= 0 && rule->steps_since_complete() >= options.success_hold_steps) {
      done = true;
      end_reason = "success";
    } else if (t >= horizon) {
      done = true;
      end_reason = r.success ? "success" : "t_max";
    }
    r.done = done;
    r.end_reason = end_reason;
    r.reward = (done && r.success) ? 1.0 : 0.0;
    r.obs = observe();
    return r;
  }
};

std::string mujoco_version() { return mj_versionString(); }

EnvOptions env_options_from_config(const core::Config& cfg) {
  EnvOptions o;
  if (cfg.has("sim.control_hz") && std::abs(cfg.get<double>("sim.control_hz") - kControlHz) > 1e-9)
    throw Error("sim.control_hz = " + std::to_string(cfg.get<double>("sim.control_hz")) +
                " but the simulator runs at " + std::to_string(kControlHz) + " Hz; set sim.control_hz = 10.0");
  o.resolution = static_cast<int>(cfg.get_or<int64_t>("sim.resolution", o.resolution));
  o.shadows = cfg.get_or<bool>("sim.shadows", o.shadows);
  o.success_hold_steps = static_cast<int>(cfg.get_or<int64_t>("sim.success_hold_steps", o.success_hold_steps));
  o.gl_backend = cfg.get_or<std::string>("sim.gl_backend", o.gl_backend);
  if (o.resolution < 8 || o.resolution > 2048) throw Error("sim.resolution must be in [8, 2048]");
  if (o.success_hold_steps < -1) throw Error("sim.success_hold_steps must be >= -1 (-1 = run to t_max)");
  return o;
}

Env::Env(const std::string& task, EnvOptions options) : impl_(std::make_unique<Impl>()) {
  impl_->options = std::move(options);
  impl_->build(task);
}
Env::~Env() = default;
Env::Env(Env&&) noexcept = default;
Env& Env::operator=(Env&&) noexcept = default;

Observation Env::reset(uint64_t seed) { return impl_->reset(seed); }
StepResult Env::step(const Action& action) { return impl_->step(action); }
Observation Env::observe() { return impl_->observe(); }
const TaskSpec& Env::task() const { return impl_->task->spec; }
const EnvOptions& Env::options() const { return impl_->options; }
int Env::t() const { return impl_->t; }
int Env::max_steps() const { return impl_->options.max_steps > 0 ? impl_->options.max_steps : impl_->task->spec.max_steps; }
uint64_t Env::seed() const { return impl_->seed; }
uint64_t Env::episode_id() const { return impl_->episode; }
bool Env::done() const { return impl_->done; }
int Env::subgoals_done() const { return impl_->rule ? impl_->rule->satisfied() : 0; }
bool Env::scripted_phase() const { return impl_->t < impl_->task->scripted_steps(); }
TaskFacts Env::task_facts() const { return impl_->has_reset ? impl_->task->facts(impl_->world) : TaskFacts{}; }
const mjModel_* Env::model() const { return impl_->model.get(); }
const mjData_* Env::data() const { return impl_->data.get(); }
const TaskInstance& Env::instance() const { return *impl_->task; }
std::array<double, 3> Env::body_pos(const std::string& body) const { return impl_->world.pos(body); }

}  // namespace mvam::sim
