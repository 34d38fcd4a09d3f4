#include "memoryvam/policy/action_chunker.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/policy/batch_rows.h"

namespace mvam::policy {

std::string to_string(StopReason reason) {
  switch (reason) {
    case StopReason::kRunning: return "running";
    case StopReason::kGate: return "gate";
    case StopReason::kMaxSteps: return "t_max";
    case StopReason::kEnded: return "ended";
  }
  return "unknown";
}

ActionChunker::ActionChunker(Policy& policy, int64_t num_envs, int64_t max_steps, int64_t replan_every,
                             bool gate_stops)
    : policy_(policy),
      num_envs_(num_envs),
      max_steps_(max_steps > 0 ? max_steps : policy.config().max_steps),
      replan_every_(replan_every > 0 ? replan_every : policy.config().replan_every),
      gate_stops_(gate_stops) {
  if (num_envs_ < 1) throw Error("ActionChunker: num_envs must be at least 1");
  if (replan_every_ > policy_.horizon())
    throw Error("ActionChunker: replan_every = " + std::to_string(replan_every_) + " exceeds the chunk length H_a = " +
                std::to_string(policy_.horizon()));
  reset();
}

void ActionChunker::reset() {
  policy_.reset(num_envs_);
  t_ = 0;
  since_plan_ = 0;
  chunk_ = at::Tensor();
  completion_ = torch::zeros({num_envs_});
  reasons_.assign(num_envs_, StopReason::kRunning);
  traces_.assign(num_envs_, {});
}

void ActionChunker::end(int64_t env) {
  if (reasons_.at(env) == StopReason::kRunning) reasons_[env] = StopReason::kEnded;
}

bool ActionChunker::all_done() const {
  for (auto r : reasons_)
    if (r == StopReason::kRunning) return false;
  return true;
}

ChunkStep ActionChunker::step(const std::vector<PolicyObservation>& observations,
                              const std::vector<std::string>& instructions) {
  if (all_done()) throw Error("ActionChunker: every episode has ended; call reset() to start new ones");
  if (static_cast<int64_t>(observations.size()) != num_envs_ || static_cast<int64_t>(instructions.size()) != num_envs_)
    throw Error("ActionChunker: give one observation and one instruction per environment (" +
                std::to_string(num_envs_) + ")");
  ChunkStep out;
  // Environments that have stopped cost nothing more: the policy computes the running ones only.
  if (!compute_stopped_) {
    std::vector<int64_t> running;
    for (int64_t b = 0; b < num_envs_; ++b)
      if (reasons_[b] == StopReason::kRunning) running.push_back(b);
    if (running != policy_.kept_rows()) policy_.keep_rows(running);
  }
  const std::vector<int64_t>& rows = policy_.kept_rows();
  const bool all_rows = static_cast<int64_t>(rows.size()) == num_envs_;
  std::vector<PolicyObservation> row_obs;
  std::vector<std::string> row_instr;
  for (int64_t b : rows) {
    row_obs.push_back(observations[b]);
    row_instr.push_back(instructions[b]);
  }
  // Replan at the first step and every replan_every steps; otherwise only feed the memory.
  if (!chunk_.defined() || since_plan_ >= replan_every_) {
    BatchPolicyOutput plan = policy_.infer_batch(row_obs, row_instr);
    if (all_rows) {
      chunk_ = plan.actions;
      completion_ = plan.completion;
      out.gate_inputs = plan.gate_inputs;
    } else {
      // The running rows get their new plan; the stopped ones keep their last values (their outputs are ignored).
      c10::InferenceMode inference;  // the plan's tensors are inference tensors
      const at::Tensor index = torch::tensor(rows, torch::kLong);
      chunk_.index_copy_(0, index, plan.actions);
      completion_.index_copy_(0, index, plan.completion);
      const auto whole = [&](const at::Tensor& t) { return scatter_rows(t, index, num_envs_); };
      const GateInputs& g = plan.gate_inputs;
      out.gate_inputs = {whole(g.vis), whole(g.memory), whole(g.memory_mask), whole(g.lang)};
    }
    since_plan_ = 0;
    out.replanned = true;
    out.timing = plan.timing;
  } else {
    out.timing = policy_.observe_batch(row_obs, row_instr);
  }
  out.actions = chunk_.select(1, since_plan_).clone();  // [B, 7]
  out.completion = completion_.clone();
  ++since_plan_;
  ++t_;
  // Stop rules: the gate first (it is read on the step it fires), then the step budget.
  const auto q = completion_.accessor<float, 1>();
  for (int64_t b = 0; b < num_envs_; ++b) {
    traces_[b].push_back(q[b]);
    if (reasons_[b] != StopReason::kRunning) continue;
    if (gate_stops_ && out.replanned && q[b] >= policy_.config().tau) reasons_[b] = StopReason::kGate;
    else if (t_ >= max_steps_) reasons_[b] = StopReason::kMaxSteps;
  }
  out.reason = reasons_;
  return out;
}

}  // namespace mvam::policy
