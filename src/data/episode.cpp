#include "memoryvam/data/episode.h"

#include <ATen/ATen.h>
#include <fmt/format.h>

#include <cstring>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::data {

namespace {

// A tensor field must exist, have the right dtype and the right shape.
void check_field(const at::Tensor& t, const std::vector<int64_t>& shape, at::ScalarType dtype,
                 const std::string& name) {
  if (!t.defined()) throw Error("episode field " + name + " is missing (undefined tensor)");
  if (t.scalar_type() != dtype)
    throw Error(fmt::format("episode field {} has dtype {}, expected {}", name, c10::toString(t.scalar_type()),
                            c10::toString(dtype)));
  check_shape(t, shape, "episode field " + name);
}

// Copies a vector into a freshly allocated tensor of the given shape.
template <typename T>
at::Tensor to_tensor(const std::vector<T>& v, std::vector<int64_t> shape, at::ScalarType dtype) {
  at::Tensor t = at::empty(shape, at::TensorOptions().dtype(dtype));
  if (!v.empty()) std::memcpy(t.data_ptr(), v.data(), v.size() * sizeof(T));
  return t;
}

bool tensors_equal(const at::Tensor& a, const at::Tensor& b) {
  if (a.defined() != b.defined()) return false;
  if (!a.defined()) return true;
  return a.scalar_type() == b.scalar_type() && a.sizes() == b.sizes() && at::equal(a, b);
}

}  // namespace

int64_t Episode::length() const { return actions.defined() ? actions.size(0) : 0; }

void Episode::validate() const {
  const int64_t T = length();
  check_field(actions, {T, kActionDim}, at::kFloat, "actions");
  // Images may be left out by a metadata-only read; when present both cameras must agree.
  if (agentview_rgb.defined() || eye_in_hand_rgb.defined()) {
    check_field(agentview_rgb, {T, -1, -1, 3}, at::kByte, "obs/agentview_rgb");
    check_field(eye_in_hand_rgb, {T, -1, -1, 3}, at::kByte, "obs/eye_in_hand_rgb");
  }
  check_field(ee_pos, {T, 3}, at::kFloat, "obs/ee_pos");
  check_field(ee_ori, {T, 3}, at::kFloat, "obs/ee_ori");
  check_field(gripper_states, {T, 2}, at::kFloat, "obs/gripper_states");
  check_field(joint_states, {T, -1}, at::kFloat, "obs/joint_states");
  check_field(rewards, {T}, at::kFloat, "rewards");
  check_field(dones, {T}, at::kByte, "dones");
  check_field(subgoal_progress, {T}, at::kInt, "subgoal_progress");
}

EpisodeBuilder::EpisodeBuilder(std::string task, std::string instruction, uint64_t seed, int64_t height,
                               int64_t width, int64_t joint_dim)
    : task_(std::move(task)),
      instruction_(std::move(instruction)),
      seed_(seed),
      height_(height),
      width_(width),
      joint_dim_(joint_dim) {
  if (height <= 0 || width <= 0) throw Error(fmt::format("EpisodeBuilder: image size {}x{} must be positive", height, width));
  if (joint_dim < 0) throw Error("EpisodeBuilder: joint_dim must be >= 0");
}

void EpisodeBuilder::add_step(const StepRecord& s) {
  // Check every size first so a bad step leaves the builder unchanged.
  auto need = [&](const std::vector<float>& v, size_t n, const char* name) {
    if (v.size() != n)
      throw Error(fmt::format("EpisodeBuilder step {}: {} has {} values, expected {}", length_, name, v.size(), n));
  };
  need(s.ee_pos, 3, "ee_pos");
  need(s.ee_ori, 3, "ee_ori");
  need(s.gripper_states, 2, "gripper_states");
  need(s.joint_states, static_cast<size_t>(joint_dim_), "joint_states");
  need(s.action, kActionDim, "action");
  if (!s.agentview_rgb || !s.eye_in_hand_rgb)
    throw Error(fmt::format("EpisodeBuilder step {}: an image pointer is null", length_));

  // Append images and low-dimensional values to the contiguous buffers.
  const size_t frame = static_cast<size_t>(height_ * width_ * 3);
  agentview_.insert(agentview_.end(), s.agentview_rgb, s.agentview_rgb + frame);
  eye_in_hand_.insert(eye_in_hand_.end(), s.eye_in_hand_rgb, s.eye_in_hand_rgb + frame);
  ee_pos_.insert(ee_pos_.end(), s.ee_pos.begin(), s.ee_pos.end());
  ee_ori_.insert(ee_ori_.end(), s.ee_ori.begin(), s.ee_ori.end());
  gripper_.insert(gripper_.end(), s.gripper_states.begin(), s.gripper_states.end());
  joints_.insert(joints_.end(), s.joint_states.begin(), s.joint_states.end());
  actions_.insert(actions_.end(), s.action.begin(), s.action.end());
  rewards_.push_back(s.reward);
  dones_.push_back(s.done ? 1 : 0);
  progress_.push_back(s.subgoal_progress);
  ++length_;
}

Episode EpisodeBuilder::finish(bool success) {
  const int64_t T = length_;
  // LIBERO marks the final step done even when the episode ended on the horizon.
  if (T > 0) dones_.back() = 1;
  Episode ep;
  ep.task = task_;
  ep.instruction = instruction_;
  ep.seed = seed_;
  ep.success = success;
  ep.actions = to_tensor(actions_, {T, kActionDim}, at::kFloat);
  ep.agentview_rgb = to_tensor(agentview_, {T, height_, width_, 3}, at::kByte);
  ep.eye_in_hand_rgb = to_tensor(eye_in_hand_, {T, height_, width_, 3}, at::kByte);
  ep.ee_pos = to_tensor(ee_pos_, {T, 3}, at::kFloat);
  ep.ee_ori = to_tensor(ee_ori_, {T, 3}, at::kFloat);
  ep.gripper_states = to_tensor(gripper_, {T, 2}, at::kFloat);
  ep.joint_states = to_tensor(joints_, {T, joint_dim_}, at::kFloat);
  ep.rewards = to_tensor(rewards_, {T}, at::kFloat);
  ep.dones = to_tensor(dones_, {T}, at::kByte);
  ep.subgoal_progress = to_tensor(progress_, {T}, at::kInt);
  // Reset the buffers for the next episode.
  agentview_.clear();
  eye_in_hand_.clear();
  dones_.clear();
  ee_pos_.clear();
  ee_ori_.clear();
  gripper_.clear();
  joints_.clear();
  actions_.clear();
  rewards_.clear();
  progress_.clear();
  length_ = 0;
  return ep;
}

bool episodes_equal(const Episode& a, const Episode& b) {
  return a.task == b.task && a.instruction == b.instruction && a.seed == b.seed && a.success == b.success &&
         tensors_equal(a.actions, b.actions) && tensors_equal(a.agentview_rgb, b.agentview_rgb) &&
         tensors_equal(a.eye_in_hand_rgb, b.eye_in_hand_rgb) && tensors_equal(a.ee_pos, b.ee_pos) &&
         tensors_equal(a.ee_ori, b.ee_ori) && tensors_equal(a.gripper_states, b.gripper_states) &&
         tensors_equal(a.joint_states, b.joint_states) && tensors_equal(a.rewards, b.rewards) &&
         tensors_equal(a.dones, b.dones) && tensors_equal(a.subgoal_progress, b.subgoal_progress);
}

}  // namespace mvam::data
