#pragma once
// Private: the generated tabletop scene (MJCF text), object geometry shared by scenes, rules and experts, and a
// thin World view over (mjModel, mjData) with the handful of operations tasks need.
#include <mujoco/mujoco.h>

#include <array>
#include <cmath>
#include <string>
#include <vector>

namespace mvam::sim {

using Vec3 = std::array<double, 3>;

/// Object kinds. Every body's frame sits at the centre of its bottom face, so "resting on a surface at height h"
/// means body z == h; containers are boxes with walls of at least 1.5 cm (thinner walls let fingers push through).
enum class ObjectKind { Bowl, Bottle, Cheese, Basket, Cup, Toy };

struct ObjectGeometry {
  double half_width;    ///< outer half extent along y (the grasp axis)
  double half_depth;    ///< outer half extent along x
  double height;        ///< total height
  double grasp_height;  ///< tool-centre-point height above the bottom for a grasp
  double wall;          ///< wall thickness for containers, 0 otherwise
};
const ObjectGeometry& geometry(ObjectKind kind);

struct ObjectSpec {
  std::string name;  ///< body name; its free joint is "<name>_free"
  ObjectKind kind;
  std::array<float, 4> rgba;
};

/// Everything a task puts on the table. Plates are mocap bodies (static, but placed per episode).
struct SceneSpec {
  std::vector<ObjectSpec> objects;
  int num_plates = 0;  ///< bodies "plate0", "plate1", ...
};

// Fixed scene numbers.
inline constexpr double kPlateHalf = 0.06;         ///< plates are 12 x 12 cm
inline constexpr double kPlateTop = 0.008;         ///< plate thickness = height of its top face
inline constexpr double kTcpBelowPalm = 0.09;      ///< tool centre point below the hand's origin
inline constexpr double kFingerMax = 0.06;         ///< max opening of each finger from the centre
inline constexpr double kSafeHeight = 0.15;        ///< transport height of the tool centre point
inline constexpr Vec3 kHomeTcp = {-0.10, 0.0, 0.25};  ///< where the gripper starts and rests

/// The MJCF document of `scene` (offscreen buffer `offscreen` pixels square).
std::string scene_xml(const SceneSpec& scene, int offscreen);

/// A view of the live simulation with name lookups; it owns nothing.
struct World {
  const mjModel* m = nullptr;
  mjData* d = nullptr;

  int body(const std::string& name) const;
  Vec3 pos(int body) const { return {d->xpos[3 * body], d->xpos[3 * body + 1], d->xpos[3 * body + 2]}; }
  Vec3 pos(const std::string& name) const { return pos(body(name)); }
  /// Cosine between the body's z axis and world up (1 = upright).
  double upright(int body) const { return d->xmat[9 * body + 8]; }
  /// Puts a free body at `p` (bottom centre) with yaw `yaw`, at rest.
  void set_free_pose(int body, const Vec3& p, double yaw = 0.0);
  /// Puts a mocap body at `p` with identity orientation.
  void set_mocap(int body, const Vec3& p);
  /// Tool centre point (between the fingertips) in world coordinates.
  Vec3 tcp() const;
  /// Current finger openings (m).
  std::array<double, 2> fingers() const;
};

inline double dist_xy(const Vec3& a, const Vec3& b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1];
  return std::sqrt(dx * dx + dy * dy);
}

}  // namespace mvam::sim
