#pragma once
// The settings the trainers read the same way: the loop (batch size, step budget, checkpoint and log cadence), each
// under its own prefix ("stage1.", "stage2.", "train.ae_"), and the memory-loss keys both stages share.
//
//   mvam::train::read_loop_options(cfg, "stage2.", options);   // stage2.batch_size, stage2.max_steps, ...
#include <cstdint>
#include <string>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/train/trainer.h"

namespace mvam::train {

/// Reads <prefix>batch_size, max_steps, checkpoint_every, keep_every and log_every into `o` (keys that are absent
/// keep o's values) and validates them: batch_size, checkpoint_every, log_every >= 1, max_steps, keep_every >= 0.
template <class Options>
void read_loop_options(const core::Config& cfg, const std::string& prefix, Options& o) {
  o.batch_size = cfg.get_or<int64_t>(prefix + "batch_size", o.batch_size);
  o.max_steps = cfg.get_or<int64_t>(prefix + "max_steps", o.max_steps);
  o.checkpoint_every = cfg.get_or<int64_t>(prefix + "checkpoint_every", o.checkpoint_every);
  o.log_every = cfg.get_or<int64_t>(prefix + "log_every", o.log_every);
  o.keep_every = cfg.get_or<int64_t>(prefix + "keep_every", o.keep_every);
  if (o.keep_every < 0) throw Error(prefix + "keep_every must be >= 0 (0 keeps no extra checkpoints), got " +
                                    std::to_string(o.keep_every));
  if (o.batch_size < 1) throw Error(prefix + "batch_size must be >= 1, got " + std::to_string(o.batch_size));
  if (o.max_steps < 0) throw Error(prefix + "max_steps must be >= 0, got " + std::to_string(o.max_steps));
  if (o.checkpoint_every < 1 || o.log_every < 1)
    throw Error(prefix + "checkpoint_every and " + prefix + "log_every must be >= 1");
}

/// The training loop's options for one run of a trainer: the trainer's cadence and optimizer, with this run's folder,
/// step budget, wall-clock budget, progress label and, for a data-parallel run, its ranks.
template <class Options>
TrainerOptions trainer_options(const Options& o, const std::string& run_dir, int64_t max_steps, double minutes,
                               const std::string& label, std::shared_ptr<dist::ProcessGroup> group) {
  TrainerOptions t;
  t.run_dir = run_dir;
  t.max_steps = max_steps;
  t.minutes = minutes;
  t.checkpoint_every = o.checkpoint_every;
  t.keep_every = o.keep_every;
  t.log_every = o.log_every;
  t.optimizer = o.optimizer;
  t.label = label;
  t.group = std::move(group);
  return t;
}

/// The keys Stage 1 and Stage 2 both read outside their own section: cue_gate.lambda (λ_eos), history.sigma_clip
/// (training noise on the history) and policy.frame_stride. Each stage's Options::validate() checks them with
/// validate_memory_loss_options.
template <class Options>
void read_memory_loss_options(const core::Config& cfg, Options& o) {
  o.lambda_eos = cfg.get_or<double>("cue_gate.lambda", o.lambda_eos);
  o.sigma_clip = cfg.get_or<double>("history.sigma_clip", o.sigma_clip);
  o.frame_stride = cfg.get_or<int64_t>("policy.frame_stride", o.frame_stride);
}

template <class Options>
void validate_memory_loss_options(const Options& o) {
  if (o.lambda_eos < 0) throw Error("cue_gate.lambda must be >= 0");
  if (o.sigma_clip < 0) throw Error("history.sigma_clip must be >= 0");
  if (o.frame_stride < 1) throw Error("policy.frame_stride must be >= 1");
}

}  // namespace mvam::train
