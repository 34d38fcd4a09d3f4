#include "memoryvam/train/optimizer.h"

#include <algorithm>
#include <cmath>

#include <torch/nn/utils/clip_grad.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"

namespace mvam::train {

namespace {

bool starts_with(const std::string& s, const std::string& prefix) { return s.compare(0, prefix.size(), prefix) == 0; }

bool matches(const std::string& name, const std::vector<std::string>& prefixes) {
  return std::any_of(prefixes.begin(), prefixes.end(), [&](const std::string& p) { return starts_with(name, p); });
}

bool contains_any(const std::string& name, const std::vector<std::string>& parts) {
  return std::any_of(parts.begin(), parts.end(), [&](const std::string& p) { return name.find(p) != std::string::npos; });
}

}  // namespace

std::vector<ParamGroup> group_parameters(torch::nn::Module& module, const GroupRules& rules) {
  ParamGroup base{"base", {}, {}, 1.0};
  ParamGroup memory{"memory", {}, {}, rules.memory_lr_mult};
  for (auto& item : module.named_parameters(/*recurse=*/true)) {
    const std::string& name = item.key();
    at::Tensor p = item.value();
    // Frozen parameters leave autograd entirely, so no gradient is ever computed for them.
    if (matches(name, rules.frozen_prefixes)) {
      p.set_requires_grad(false);
      continue;
    }
    if (!p.requires_grad()) continue;
    const bool is_memory = matches(name, rules.memory_prefixes) || contains_any(name, rules.memory_substrings);
    // A base group restricted to named parameters freezes the rest the same way.
    if (!is_memory && rules.base_names &&
        std::find(rules.base_names->begin(), rules.base_names->end(), name) == rules.base_names->end()) {
      p.set_requires_grad(false);
      continue;
    }
    ParamGroup& g = is_memory ? memory : base;
    g.params.push_back(p);
    g.param_names.push_back(name);
  }
  std::vector<ParamGroup> out;
  if (!base.params.empty()) out.push_back(std::move(base));
  if (!memory.params.empty()) out.push_back(std::move(memory));
  if (out.empty()) throw Error("group_parameters: the model has no trainable parameters (all frozen?)");
  return out;
}

OptimizerOptions OptimizerOptions::from(const core::Config& cfg, const std::string& section) {
  OptimizerOptions o;
  o.lr(cfg.get_or<double>(section + ".lr", o.lr()));
  o.weight_decay(cfg.get_or<double>(section + ".weight_decay", o.weight_decay()));
  o.warmup_steps(cfg.get_or<int64_t>(section + ".warmup_steps", o.warmup_steps()));
  o.grad_clip(cfg.get_or<double>(section + ".grad_clip", o.grad_clip()));
  o.eps(cfg.get_or<double>(section + ".adam_eps", o.eps()));
  o.validate();
  return o;
}

void OptimizerOptions::validate() const {
  if (!(lr() > 0.0)) throw Error("optimizer: lr must be > 0 (got " + std::to_string(lr()) + ")");
  if (weight_decay() < 0.0) throw Error("optimizer: weight_decay must be >= 0");
  if (beta1() < 0.0 || beta1() >= 1.0 || beta2() < 0.0 || beta2() >= 1.0)
    throw Error("optimizer: betas must lie in [0, 1)");
  if (warmup_steps() < 0) throw Error("optimizer: warmup_steps must be >= 0");
  if (!(eps() > 0.0)) throw Error("optimizer: adam_eps must be > 0");
  if (grad_clip() < 0.0) throw Error("optimizer: grad_clip must be >= 0 (0 disables clipping)");
}

GroupedOptimizer::GroupedOptimizer(std::vector<ParamGroup> groups, OptimizerOptions options)
    : groups_(std::move(groups)), options_(options) {
  options_.validate();
  if (groups_.empty()) throw Error("GroupedOptimizer: no parameter groups");
  // Each named group splits into a decayed (matrices, convolutions) and an undecayed (biases, gains) part.
  std::vector<torch::optim::OptimizerParamGroup> lib_groups;
  for (size_t gi = 0; gi < groups_.size(); ++gi) {
    std::vector<at::Tensor> decay, no_decay;
    for (const auto& p : groups_[gi].params) (p.dim() >= 2 ? decay : no_decay).push_back(p);
    for (int part = 0; part < 2; ++part) {
      auto& ps = part == 0 ? decay : no_decay;
      if (ps.empty()) continue;
      auto o = std::make_unique<torch::optim::AdamWOptions>(options_.lr() * groups_[gi].lr_scale);
      o->betas({options_.beta1(), options_.beta2()}).eps(options_.eps()).weight_decay(part == 0 ? options_.weight_decay() : 0.0);
      lib_groups.emplace_back(ps, std::move(o));
      owner_.push_back(gi);
    }
  }
  adamw_ = std::make_unique<torch::optim::AdamW>(lib_groups, torch::optim::AdamWOptions(options_.lr()));
}

void GroupedOptimizer::zero_grad() {
  for (auto& g : groups_)
    for (auto& p : g.params)
      if (p.grad().defined()) {
        p.mutable_grad().detach_();
        p.mutable_grad().zero_();
      }
}

double GroupedOptimizer::base_lr(int64_t step) const {
  if (options_.warmup_steps() > 0 && step < options_.warmup_steps())
    return options_.lr() * static_cast<double>(step + 1) / static_cast<double>(options_.warmup_steps());
  return options_.lr();
}

double GroupedOptimizer::step(int64_t step) {
  // Scheduled learning rate per group (the schedule is a function of the step, so resuming needs no state).
  const double lr = base_lr(step);
  auto& lib_groups = adamw_->param_groups();
  for (size_t i = 0; i < lib_groups.size(); ++i)
    static_cast<torch::optim::AdamWOptions&>(lib_groups[i].options()).lr(lr * groups_[owner_[i]].lr_scale);
  // Global gradient norm over every trainable parameter, clipped when asked.
  std::vector<at::Tensor> all;
  for (auto& g : groups_)
    for (auto& p : g.params)
      if (p.grad().defined()) all.push_back(p);
  double norm = 0.0;
  if (!all.empty()) {
    if (options_.grad_clip() > 0.0) {
      norm = torch::nn::utils::clip_grad_norm_(all, options_.grad_clip());
    } else {
      double sq = 0.0;
      for (auto& p : all) sq += p.grad().pow(2).sum().item<double>();
      norm = std::sqrt(sq);
    }
  }
  adamw_->step();
  return norm;
}

double GroupedOptimizer::lr(const std::string& group) const {
  const auto& lib_groups = adamw_->param_groups();
  for (size_t i = 0; i < lib_groups.size(); ++i)
    if (groups_[owner_[i]].name == group)
      return static_cast<const torch::optim::AdamWOptions&>(lib_groups[i].options()).lr();
  throw Error("GroupedOptimizer: no parameter group named '" + group + "'");
}

int64_t GroupedOptimizer::num_trainable() const {
  int64_t n = 0;
  for (const auto& g : groups_)
    for (const auto& p : g.params) n += p.numel();
  return n;
}

}  // namespace mvam::train
