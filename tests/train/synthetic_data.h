#pragma once
// A tiny membench-like dataset for the training tests: two tasks, a bright square moving over a dark table at
// 64x64 (its path depends on the task and the demo), actions = the square's velocity, written as LIBERO HDF5.
#include <cmath>
#include <string>
#include <vector>

#include "memoryvam/data/episode.h"
#include "memoryvam/data/hdf5_dataset.h"

namespace mvam::test {

inline data::Episode synthetic_episode(int task, int demo, int64_t T, int64_t size = 64) {
  const char* names[] = {"slide_right", "slide_down"};
  const char* texts[] = {"move the block to the right", "move the block down"};
  data::EpisodeBuilder b(names[task], texts[task], static_cast<uint64_t>(demo), size, size, /*joint_dim=*/2);
  std::vector<uint8_t> img(static_cast<size_t>(size * size * 3)), eye(img.size(), 40);
  for (int64_t t = 0; t < T; ++t) {
    const double u = static_cast<double>(t) / static_cast<double>(T - 1);
    const int64_t x = task == 0 ? static_cast<int64_t>(8 + u * 40) : 20 + 4 * demo;
    const int64_t y = task == 0 ? 20 + 4 * demo : static_cast<int64_t>(8 + u * 40);
    for (int64_t r = 0; r < size; ++r)
      for (int64_t c = 0; c < size; ++c) {
        const bool in = r >= y && r < y + 12 && c >= x && c < x + 12;
        for (int64_t ch = 0; ch < 3; ++ch)
          img[static_cast<size_t>((r * size + c) * 3 + ch)] = static_cast<uint8_t>(in ? 200 + 20 * (ch == task) : 30 + r / 4);
      }
    data::StepRecord s;
    s.agentview_rgb = img.data();
    s.eye_in_hand_rgb = eye.data();
    s.ee_pos = {static_cast<float>(x) / 64.f, static_cast<float>(y) / 64.f, 0.1f};
    s.ee_ori = {0.f, 0.f, static_cast<float>(u)};
    s.gripper_states = {0.04f, -0.04f};
    s.joint_states = {static_cast<float>(u), 0.f};
    s.action = {task == 0 ? 0.5f : 0.f, task == 1 ? 0.5f : 0.f, 0.f, 0.f, 0.f, 0.f, t > T / 2 ? 1.f : -1.f};
    s.reward = t == T - 1 ? 1.f : 0.f;
    s.done = t == T - 1;
    s.subgoal_progress = t > T / 2 ? 1 : 0;
    b.add_step(s);
  }
  return b.finish(/*success=*/true);
}

/// Writes `demos` demos of task `task` (T frames each) to `path`.
inline void write_synthetic_dataset(const std::string& path, int task, int demos, int64_t T) {
  std::vector<data::Episode> eps;
  for (int d = 0; d < demos; ++d) eps.push_back(synthetic_episode(task, d, T));
  data::write_dataset(path, eps);
}

}  // namespace mvam::test
