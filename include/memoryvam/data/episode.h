#pragma once
// One demonstration episode as tensors, and a builder that assembles it step by step from plain arrays
// (so the data area never depends on the simulator; the CLI copies sim observations into it).
//
//   mvam::data::EpisodeBuilder b("bowl_x3", "pick up the bowl ...", /*seed=*/7, /*height=*/128, /*width=*/128,
//                                /*joint_dim=*/2);
//   for (...) b.add_step(step);       // one StepRecord per control step
//   mvam::data::Episode ep = b.finish(/*success=*/true);
//
// Symbols: T = steps in the episode, H x W = image size, J = joint-state width (docs/shapes.md).
#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

namespace mvam::data {

/// Width of a LIBERO-style action: [dpos(3), drot(3), grip(-1 open, +1 close)].
inline constexpr int64_t kActionDim = 7;

/// One demonstration. Every tensor has T rows; images are upright (row 0 is the top of the picture).
struct Episode {
  std::string task;         ///< registry name of the task, e.g. "bowl_x3"
  std::string instruction;  ///< the language instruction
  uint64_t seed = 0;        ///< the seed that produced the initial state (0 when unknown)
  bool success = false;     ///< whether the episode met the task's success rule (files without the attribute: true)

  at::Tensor actions;           ///< [T, 7] float32
  at::Tensor agentview_rgb;     ///< [T, H, W, 3] uint8
  at::Tensor eye_in_hand_rgb;   ///< [T, H, W, 3] uint8
  at::Tensor ee_pos;            ///< [T, 3] float32, end-effector position (m)
  at::Tensor ee_ori;            ///< [T, 3] float32, end-effector orientation (axis-angle, rad)
  at::Tensor gripper_states;    ///< [T, 2] float32, finger positions
  at::Tensor joint_states;      ///< [T, J] float32
  at::Tensor rewards;           ///< [T] float32
  at::Tensor dones;             ///< [T] uint8, 1 on the last step
  at::Tensor subgoal_progress;  ///< [T] int32, subgoals satisfied so far after each step

  /// Number of control steps T (0 for an empty episode).
  int64_t length() const;
  /// Throws mvam::Error naming the first field whose shape or dtype breaks the contract above.
  void validate() const;
};

/// One control step in plain arrays: the observation seen before acting, the action, and its outcome.
/// Images point at H*W*3 bytes, upright, row-major RGB; the builder copies everything.
struct StepRecord {
  const uint8_t* agentview_rgb = nullptr;
  const uint8_t* eye_in_hand_rgb = nullptr;
  std::vector<float> ee_pos;          ///< 3 values
  std::vector<float> ee_ori;          ///< 3 values
  std::vector<float> gripper_states;  ///< 2 values
  std::vector<float> joint_states;    ///< J values
  std::vector<float> action;          ///< 7 values
  float reward = 0.0F;
  bool done = false;
  int32_t subgoal_progress = 0;
};

/// Accumulates StepRecords into contiguous buffers, then hands out an Episode.
class EpisodeBuilder {
 public:
  EpisodeBuilder(std::string task, std::string instruction, uint64_t seed, int64_t height, int64_t width,
                 int64_t joint_dim);
  /// Appends one step; throws mvam::Error naming the field whose size is wrong or whose image is missing.
  void add_step(const StepRecord& step);
  int64_t length() const { return length_; }
  /// Builds the Episode (the last step's done flag is forced to 1, as in LIBERO) and clears the builder.
  Episode finish(bool success);

 private:
  std::string task_, instruction_;
  uint64_t seed_;
  int64_t height_, width_, joint_dim_, length_ = 0;
  std::vector<uint8_t> agentview_, eye_in_hand_, dones_;
  std::vector<float> ee_pos_, ee_ori_, gripper_, joints_, actions_, rewards_;
  std::vector<int32_t> progress_;
};

/// True when every field of `a` and `b` is equal (tensors elementwise and in shape/dtype).
bool episodes_equal(const Episode& a, const Episode& b);

}  // namespace mvam::data
