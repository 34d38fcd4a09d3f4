// The generated MJCF scene: plane table, mocap plates, free objects, mocap-welded parallel-jaw hand, two cameras.
#include "scene.h"

#include <cmath>
#include <sstream>

#include <fmt/format.h>

#include "memoryvam/core/error.h"
#include "memoryvam/sim/task.h"

namespace mvam::sim {

const ObjectGeometry& geometry(ObjectKind kind) {
  // half_width, half_depth, height, grasp_height, wall
  static const ObjectGeometry bowl{0.035, 0.035, 0.035, 0.020, 0.015};
  static const ObjectGeometry bottle{0.0225, 0.0225, 0.12, 0.055, 0.0};
  static const ObjectGeometry cheese{0.015, 0.02, 0.025, 0.014, 0.0};
  static const ObjectGeometry basket{0.045, 0.045, 0.05, 0.035, 0.015};
  static const ObjectGeometry cup{0.04, 0.04, 0.075, 0.055, 0.015};
  static const ObjectGeometry toy{0.016, 0.016, 0.052, 0.016, 0.0};
  switch (kind) {
    case ObjectKind::Bowl: return bowl;
    case ObjectKind::Bottle: return bottle;
    case ObjectKind::Cheese: return cheese;
    case ObjectKind::Basket: return basket;
    case ObjectKind::Cup: return cup;
    case ObjectKind::Toy: return toy;
  }
  return bowl;
}

namespace {

std::string rgba_str(const std::array<float, 4>& c) { return fmt::format("{} {} {} {}", c[0], c[1], c[2], c[3]); }

// An open box (container) of outer half extents hx, hy, height h and wall thickness w; open at the top, or at the
// bottom when `inverted` (a cup turned over). Geoms are placed relative to the bottom centre.
void open_box(std::ostringstream& x, const std::string& name, double hx, double hy, double h, double w,
              double bottom, bool inverted, const std::string& rgba, double density) {
  const double wh = w / 2;
  const double base_z = inverted ? h - bottom / 2 : bottom / 2;
  // Walls stand on the base (or hang from it when inverted) so that only one box touches the support: fewer contacts.
  const double wall_half = (h - bottom) / 2;
  const double wall_z = inverted ? wall_half : bottom + wall_half;
  // An inverted cup rests on four small feet instead of its four walls (4 contacts instead of 16): its walls are in
  // collision class 2, which the fingers and other cups see but the table does not.
  const std::string wall_class = inverted ? " contype=\"2\" conaffinity=\"2\"" : "";
  if (inverted)
    for (int i = 0; i < 4; ++i)
      x << fmt::format("      <geom type=\"sphere\" size=\"0.004\" pos=\"{} {} 0.004\" rgba=\"{}\" density=\"{}\"/>\n",
                       (i & 1 ? 1 : -1) * (hx - wh), (i & 2 ? 1 : -1) * (hy - wh), rgba, density);
  x << fmt::format("      <geom name=\"{}_base\" type=\"box\" size=\"{} {} {}\" pos=\"0 0 {}\" rgba=\"{}\" density=\"{}\"/>\n",
                   name, hx, hy, bottom / 2, base_z, rgba, density);
  x << fmt::format("      <geom name=\"{}_wx0\" type=\"box\" size=\"{} {} {}\" pos=\"{} 0 {}\" rgba=\"{}\" density=\"{}\"{}/>\n",
                   name, wh, hy, wall_half, hx - wh, wall_z, rgba, density, wall_class);
  x << fmt::format("      <geom name=\"{}_wx1\" type=\"box\" size=\"{} {} {}\" pos=\"{} 0 {}\" rgba=\"{}\" density=\"{}\"{}/>\n",
                   name, wh, hy, wall_half, -(hx - wh), wall_z, rgba, density, wall_class);
  x << fmt::format("      <geom name=\"{}_wy0\" type=\"box\" size=\"{} {} {}\" pos=\"0 {} {}\" rgba=\"{}\" density=\"{}\"{}/>\n",
                   name, hx - w, wh, wall_half, hy - wh, wall_z, rgba, density, wall_class);
  x << fmt::format("      <geom name=\"{}_wy1\" type=\"box\" size=\"{} {} {}\" pos=\"0 {} {}\" rgba=\"{}\" density=\"{}\"{}/>\n",
                   name, hx - w, wh, wall_half, -(hy - wh), wall_z, rgba, density, wall_class);
}

void object_body(std::ostringstream& x, const ObjectSpec& o, int index) {
  const auto& g = geometry(o.kind);
  const std::string rgba = rgba_str(o.rgba);
  // Objects start parked far apart below the table edge; reset() places them.
  x << fmt::format("    <body name=\"{}\" pos=\"{} 0.9 0\">\n      <freejoint name=\"{}_free\"/>\n", o.name,
                   -0.8 + 0.2 * index, o.name);
  switch (o.kind) {
    case ObjectKind::Bowl:
      open_box(x, o.name, g.half_depth, g.half_width, g.height, g.wall, 0.008, false, rgba, 500);
      break;
    case ObjectKind::Basket:
      open_box(x, o.name, g.half_depth, g.half_width, g.height, g.wall, 0.008, false, rgba, 400);
      break;
    case ObjectKind::Cup:
      open_box(x, o.name, g.half_depth, g.half_width, g.height, g.wall, 0.008, true, rgba, 300);
      break;
    case ObjectKind::Bottle:
      // A square-section body (box-box contact rests flat on plates) with a round neck.
      x << fmt::format("      <geom type=\"box\" size=\"{} {} {}\" pos=\"0 0 {}\" rgba=\"{}\" density=\"500\"/>\n",
                       g.half_depth, g.half_width, 0.045, 0.045, rgba);
      x << fmt::format("      <geom type=\"cylinder\" size=\"0.012 0.015\" pos=\"0 0 0.105\" rgba=\"{}\" density=\"500\"/>\n",
                       rgba);
      break;
    case ObjectKind::Cheese:
      x << fmt::format("      <geom type=\"box\" size=\"{} {} {}\" pos=\"0 0 {}\" rgba=\"{}\" density=\"900\"/>\n",
                       g.half_depth, g.half_width, g.height / 2, g.height / 2, rgba);
      break;
    case ObjectKind::Toy:
      // A block body with a round head.
      x << fmt::format("      <geom type=\"box\" size=\"{} {} {}\" pos=\"0 0 {}\" rgba=\"{}\" density=\"800\"/>\n",
                       g.half_depth, g.half_width, 0.016, 0.016, rgba);
      x << fmt::format("      <geom type=\"sphere\" size=\"0.012\" pos=\"0 0 0.04\" rgba=\"0.95 0.85 0.7 1\" density=\"800\"/>\n");
      break;
  }
  x << "    </body>\n";
}

}  // namespace

std::string scene_xml(const SceneSpec& scene, int offscreen) {
  std::ostringstream x;
  x << "<mujoco model=\"membench\">\n";
  x << "  <compiler angle=\"radian\" autolimits=\"true\"/>\n";
  // Friction grasping needs an elliptic cone, a high impratio and a small timestep (DESIGN.md, Simulation facts).
  x << fmt::format("  <option timestep=\"{}\" cone=\"elliptic\" impratio=\"10\" gravity=\"0 0 -9.81\"/>\n", kPhysicsTimestep);
  x << fmt::format("  <visual><global offwidth=\"{0}\" offheight=\"{0}\"/><quality shadowsize=\"1024\" offsamples=\"0\"/>"
                   "<headlight ambient=\"0.45 0.45 0.45\" diffuse=\"0.5 0.5 0.5\" specular=\"0 0 0\"/></visual>\n",
                   offscreen);
  x << "  <default>\n"
       "    <geom condim=\"4\" friction=\"1 0.01 0.001\" solref=\"0.01 1\" solimp=\"0.95 0.99 0.001\"/>\n"
       "    <joint damping=\"0.0\"/>\n"
       "  </default>\n";
  x << "  <worldbody>\n";
  x << "    <light directional=\"true\" pos=\"0.3 0.2 1.5\" dir=\"-0.2 -0.1 -1\" diffuse=\"0.5 0.5 0.5\" castshadow=\"true\"/>\n";
  x << "    <geom name=\"table\" type=\"plane\" size=\"0.55 0.55 0.02\" rgba=\"0.62 0.5 0.38 1\"/>\n";
  // Agent view: in front of the table (+x), looking down at its centre; image right = world +y.
  x << "    <camera name=\"agentview\" pos=\"0.62 0 0.55\" xyaxes=\"0 1 0 -0.66 0 0.75\" fovy=\"50\"/>\n";
  for (int i = 0; i < scene.num_plates; ++i)
    x << fmt::format("    <body name=\"plate{0}\" mocap=\"true\" pos=\"{1} -0.9 0\"><geom name=\"plate{0}\" type=\"box\" "
                     "size=\"{2} {2} {3}\" pos=\"0 0 {3}\" rgba=\"0.92 0.92 0.88 1\"/></body>\n",
                     i, -0.8 + 0.2 * i, kPlateHalf, kPlateTop / 2);
  for (size_t i = 0; i < scene.objects.size(); ++i) object_body(x, scene.objects[i], int(i));
  // The hand: a mocap target, and a free body welded to it carrying two slide fingers (position-controlled).
  const Vec3& h = kHomeTcp;
  x << fmt::format("    <body name=\"hand_target\" mocap=\"true\" pos=\"{} {} {}\"/>\n", h[0], h[1], h[2] + kTcpBelowPalm);
  x << fmt::format("    <body name=\"hand\" pos=\"{} {} {}\">\n", h[0], h[1], h[2] + kTcpBelowPalm);
  x << "      <freejoint name=\"hand_free\"/>\n"
       "      <inertial pos=\"0 0 0\" mass=\"0.4\" diaginertia=\"0.002 0.002 0.002\"/>\n"
       "      <geom name=\"palm\" type=\"box\" size=\"0.02 0.078 0.01\" rgba=\"0.25 0.25 0.28 1\" mass=\"0\"/>\n"
       "      <camera name=\"eye_in_hand\" pos=\"0.035 0 -0.01\" xyaxes=\"0 -1 0 1 0 0\" fovy=\"80\"/>\n"
       "      <site name=\"tcp\" pos=\"0 0 -0.09\" size=\"0.004\" group=\"4\"/>\n";
  for (int side = 0; side < 2; ++side) {
    const double s = side == 0 ? 1.0 : -1.0;
    const char* n = side == 0 ? "finger_l" : "finger_r";
    x << fmt::format("      <body name=\"{0}\" pos=\"0 0 0\">\n"
                     "        <joint name=\"{0}\" type=\"slide\" axis=\"0 {1} 0\" range=\"0 {2}\" armature=\"0.05\" damping=\"8\"/>\n"
                     "        <geom name=\"{0}\" type=\"box\" size=\"0.012 0.006 0.045\" pos=\"0 {3} -0.055\" friction=\"1.5 0.02 0.002\" contype=\"3\" conaffinity=\"3\" "
                     "rgba=\"0.35 0.35 0.4 1\" mass=\"0.05\"/>\n"
                     "      </body>\n",
                     n, s, kFingerMax, s * 0.006);
  }
  x << "    </body>\n";
  x << "  </worldbody>\n";
  x << "  <equality><weld body1=\"hand_target\" body2=\"hand\" solref=\"0.01 1\"/></equality>\n";
  x << "  <contact><exclude body1=\"hand\" body2=\"finger_l\"/><exclude body1=\"hand\" body2=\"finger_r\"/>"
       "<exclude body1=\"finger_l\" body2=\"finger_r\"/></contact>\n";
  x << fmt::format("  <actuator>\n"
                   "    <position name=\"finger_l\" joint=\"finger_l\" kp=\"300\" ctrlrange=\"0 {0}\" forcerange=\"-15 15\"/>\n"
                   "    <position name=\"finger_r\" joint=\"finger_r\" kp=\"300\" ctrlrange=\"0 {0}\" forcerange=\"-15 15\"/>\n"
                   "  </actuator>\n",
                   kFingerMax);
  x << "</mujoco>\n";
  return x.str();
}

int World::body(const std::string& name) const {
  const int id = mj_name2id(m, mjOBJ_BODY, name.c_str());
  if (id < 0) throw Error("sim: the scene has no body '" + name + "'");
  return id;
}

void World::set_free_pose(int b, const Vec3& p, double yaw) {
  const int j = m->body_jntadr[b];
  if (j < 0 || m->jnt_type[j] != mjJNT_FREE) throw Error("sim: body " + std::to_string(b) + " has no free joint");
  mjtNum* q = d->qpos + m->jnt_qposadr[j];
  q[0] = p[0], q[1] = p[1], q[2] = p[2];
  q[3] = std::cos(yaw / 2), q[4] = 0, q[5] = 0, q[6] = std::sin(yaw / 2);
  mjtNum* v = d->qvel + m->jnt_dofadr[j];
  for (int i = 0; i < 6; ++i) v[i] = 0;
}

void World::set_mocap(int b, const Vec3& p) {
  const int k = m->body_mocapid[b];
  if (k < 0) throw Error("sim: body " + std::to_string(b) + " is not a mocap body");
  for (int i = 0; i < 3; ++i) d->mocap_pos[3 * k + i] = p[i];
  d->mocap_quat[4 * k] = 1, d->mocap_quat[4 * k + 1] = 0, d->mocap_quat[4 * k + 2] = 0, d->mocap_quat[4 * k + 3] = 0;
}

Vec3 World::tcp() const {
  const int s = mj_name2id(m, mjOBJ_SITE, "tcp");
  return {d->site_xpos[3 * s], d->site_xpos[3 * s + 1], d->site_xpos[3 * s + 2]};
}

std::array<double, 2> World::fingers() const {
  const int l = m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, "finger_l")];
  const int r = m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, "finger_r")];
  return {d->qpos[l], d->qpos[r]};
}

}  // namespace mvam::sim
