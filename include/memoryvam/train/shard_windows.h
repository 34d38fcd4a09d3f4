#pragma once
// A data-parallel rank's share of a step's windows: the sampler draws the global batch (batch · ranks windows, a
// function of (seed, step) alone) and rank k keeps windows [k · batch, (k + 1) · batch), so N ranks of `batch`
// train on exactly the windows one process of N · batch does (core/batch_shard.h).
#include <cstdint>
#include <vector>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/data/window_sampler.h"

namespace mvam::train {

/// This rank's `batch` windows of step `step` (all of them without a shard).
inline std::vector<data::Window> shard_windows(const data::WindowSampler& sampler, int64_t step, int64_t batch) {
  const core::BatchShard& s = core::current_batch_shard();
  std::vector<data::Window> all = sampler.sample(step, batch * s.count);
  if (s.count == 1) return all;
  return {all.begin() + s.index * batch, all.begin() + (s.index + 1) * batch};
}

}  // namespace mvam::train
