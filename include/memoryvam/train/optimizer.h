#pragma once
// AdamW with named parameter groups: the base group at the base learning rate, the memory group (Recap
// Compressor, recon decoder, Cue Gate, memory K/V projections) at m_mem = 10x the base rate (paper, Stage 1),
// and frozen parameters that get requires_grad = false and never enter the optimizer (Stage 2's backbone).
//
//   mvam::train::GroupRules rules;
//   rules.memory_prefixes = {"recap.", "gate."};
//   rules.frozen_prefixes = {"backbone."};
//   auto groups = mvam::train::group_parameters(model, rules);
//   mvam::train::GroupedOptimizer opt(groups, mvam::train::OptimizerOptions::from(cfg, "stage1"));
//   opt.zero_grad(); loss.backward(); opt.step(step);   // sets the scheduled lr, clips, steps
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <torch/arg.h>
#include <torch/nn/module.h>
#include <torch/optim/adamw.h>

#include "memoryvam/core/config.h"

namespace mvam::train {

/// One optimizer group: its parameters and its learning rate as a multiple of the base rate.
struct ParamGroup {
  std::string name;
  std::vector<at::Tensor> params;
  /// Names of the parameters, parallel to `params` (for reports and tests).
  std::vector<std::string> param_names;
  /// lr of this group = base lr x lr_scale.
  double lr_scale = 1.0;
};

/// How named parameters are split. A name matches a prefix when it starts with it; frozen wins over memory.
struct GroupRules {
  /// Parameters trained at memory_lr_mult x the base lr.
  std::vector<std::string> memory_prefixes;
  /// Parameters frozen: requires_grad is set to false and they are in no group.
  std::vector<std::string> frozen_prefixes;
  /// Name substrings that also count as memory (e.g. "mem_k" for per-layer memory K/V projections).
  std::vector<std::string> memory_substrings;
  /// lr multiple of the memory group (m_mem).
  double memory_lr_mult = 10.0;
  /// When set, only these parameters (exact names) may join the base group; every other parameter outside the
  /// memory group is frozen like frozen_prefixes (Stage 1 with stage1.trainable = "attention").
  std::optional<std::vector<std::string>> base_names;
};

/// Splits `module`'s parameters into groups "base" and "memory" (empty groups are dropped) and freezes the
/// frozen ones (and, with rules.base_names, the non-memory parameters it does not list). Parameters that already
/// have requires_grad = false stay frozen and go in no group.
std::vector<ParamGroup> group_parameters(torch::nn::Module& module, const GroupRules& rules);

/// Optimiser hyper-parameters, read from a [stage1] / [stage2] / [autoencoder] section.
struct OptimizerOptions {
  TORCH_ARG(double, lr) = 1e-4;
  TORCH_ARG(double, weight_decay) = 0.01;
  TORCH_ARG(double, beta1) = 0.9;
  TORCH_ARG(double, beta2) = 0.999;
  TORCH_ARG(double, eps) = 1e-8;
  /// Linear warm-up from 0 over this many steps (0: none).
  TORCH_ARG(int64_t, warmup_steps) = 0;
  /// Global gradient-norm clip (0: off).
  TORCH_ARG(double, grad_clip) = 1.0;
 public:  // TORCH_ARG leaves the access private
  /// Reads lr, weight_decay, warmup_steps, grad_clip, adam_eps from `section` (missing keys keep the defaults) and
  /// validates: lr > 0, weight_decay >= 0, 0 <= betas < 1, warmup >= 0, grad_clip >= 0.
  static OptimizerOptions from(const core::Config& cfg, const std::string& section);
  void validate() const;
};

/// AdamW over named groups with a warm-up schedule and gradient clipping. Weight decay is applied only to
/// tensors with two or more dimensions (not to biases and norm gains), so each named group becomes up to two
/// libtorch groups; `state()` order is fixed by the group order, which makes checkpoints reload bit-exactly.
class GroupedOptimizer {
 public:
  GroupedOptimizer(std::vector<ParamGroup> groups, OptimizerOptions options);

  void zero_grad();
  /// Sets every group's lr for `step` (0-based number of steps already taken), clips the global gradient
  /// norm and takes one AdamW step. Returns the gradient norm before clipping.
  double step(int64_t step);
  /// The scheduled base lr at `step`.
  double base_lr(int64_t step) const;
  /// Current lr of the named group; throws mvam::Error for an unknown name.
  double lr(const std::string& group) const;

  const std::vector<ParamGroup>& groups() const { return groups_; }
  torch::optim::AdamW& adamw() { return *adamw_; }
  const torch::optim::AdamW& adamw() const { return *adamw_; }
  /// Number of parameters (scalars) the optimizer updates.
  int64_t num_trainable() const;

 private:
  std::vector<ParamGroup> groups_;
  OptimizerOptions options_;
  std::unique_ptr<torch::optim::AdamW> adamw_;
  /// Index into groups_ of each libtorch param group.
  std::vector<size_t> owner_;
};

}  // namespace mvam::train
