#pragma once
// The loop settings every trainer reads the same way, each under its own config prefix ("stage1.", "stage2.",
// "train.ae_"): batch size, step budget, checkpoint and log cadence.
//
//   mvam::train::read_loop_options(cfg, "stage2.", options);   // stage2.batch_size, stage2.max_steps, ...
#include <cstdint>
#include <string>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"

namespace mvam::train {

/// Reads <prefix>batch_size, max_steps, checkpoint_every and log_every into `o` (keys that are absent keep o's
/// values) and validates them: batch_size, checkpoint_every, log_every >= 1, max_steps >= 0.
template <class Options>
void read_loop_options(const core::Config& cfg, const std::string& prefix, Options& o) {
  o.batch_size = cfg.get_or<int64_t>(prefix + "batch_size", o.batch_size);
  o.max_steps = cfg.get_or<int64_t>(prefix + "max_steps", o.max_steps);
  o.checkpoint_every = cfg.get_or<int64_t>(prefix + "checkpoint_every", o.checkpoint_every);
  o.log_every = cfg.get_or<int64_t>(prefix + "log_every", o.log_every);
  if (o.batch_size < 1) throw Error(prefix + "batch_size must be >= 1, got " + std::to_string(o.batch_size));
  if (o.max_steps < 0) throw Error(prefix + "max_steps must be >= 0, got " + std::to_string(o.max_steps));
  if (o.checkpoint_every < 1 || o.log_every < 1)
    throw Error(prefix + "checkpoint_every and " + prefix + "log_every must be >= 1");
}

}  // namespace mvam::train
