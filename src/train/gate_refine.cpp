#include "memoryvam/train/gate_refine.h"

#include <cmath>

#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include "memoryvam/core/error.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/core/safetensors.h"

namespace mvam::train {

void GateRollouts::add(const policy::GateInputs& in, int64_t b, bool is_complete, int64_t subgoals_done,
                       int64_t episode_index) {
  if (!in.vis.defined()) throw Error("gate rollouts: the policy has no Cue Gate (variant \"none\")");
  if (episode_index < 0 || episode_index >= static_cast<int64_t>(episodes.size()))
    throw Error("gate rollouts: episode " + std::to_string(episode_index) + " was not added");
  // clone() outside InferenceMode turns the runtime's inference tensors into ordinary ones autograd can save.
  vis.push_back(in.vis[b].to(torch::kFloat).clone());
  memory.push_back(in.memory[b].to(torch::kFloat).clone());
  memory_mask.push_back(in.memory_mask[b].clone());
  lang.push_back(in.lang[b].to(torch::kFloat).clone());
  complete.push_back(is_complete);
  subgoals.push_back(subgoals_done);
  episode.push_back(episode_index);
}

namespace {
constexpr const char* kRolloutsFormat = "memoryvam-gate-rollouts-v1";
}

void save_gate_rollouts(const std::string& path, const GateRollouts& d) {
  if (d.size() == 0) throw Error("gate rollouts: nothing to save to " + path);
  core::TensorFile f;
  f.tensors["vis"] = torch::stack(d.vis);
  f.tensors["memory"] = torch::stack(d.memory);
  f.tensors["memory_mask"] = torch::stack(d.memory_mask).to(torch::kUInt8);
  f.tensors["lang"] = torch::stack(d.lang);
  std::vector<uint8_t> c(d.complete.begin(), d.complete.end());
  f.tensors["complete"] = torch::tensor(c, torch::kUInt8);
  f.tensors["subgoals"] = torch::tensor(d.subgoals, torch::kLong);
  f.tensors["episode"] = torch::tensor(d.episode, torch::kLong);
  nlohmann::json eps = nlohmann::json::array();
  for (const auto& e : d.episodes) eps.push_back({{"task", e.task}, {"seed", e.seed}, {"success_at_end", e.success_at_end}});
  f.metadata = {{"format", kRolloutsFormat}, {"episodes", eps.dump()}, {"source", d.source}};
  core::write_safetensors(path, f);
}

GateRollouts load_gate_rollouts(const std::string& path) {
  const core::TensorFile f = core::read_safetensors(path);
  auto it = f.metadata.find("format");
  if (it == f.metadata.end() || it->second != kRolloutsFormat)
    throw Error(path + " is not a gate-rollouts file (written by `memoryvam train gate` as rollouts.safetensors)");
  GateRollouts d;
  d.source = f.metadata.count("source") ? f.metadata.at("source") : "";
  try {
    for (const auto& e : nlohmann::json::parse(f.metadata.at("episodes")))
      d.episodes.push_back({e.at("task").get<std::string>(), e.at("seed").get<int64_t>(), e.at("success_at_end").get<bool>()});
    const at::Tensor vis = f.tensors.at("vis"), mem = f.tensors.at("memory"), mask = f.tensors.at("memory_mask"),
                     lang = f.tensors.at("lang"), complete = f.tensors.at("complete"), episode = f.tensors.at("episode");
    const int64_t n = vis.size(0);
    // Files written before the subgoal count was recorded lack it: -1 per row.
    const at::Tensor subgoals =
        f.tensors.count("subgoals") ? f.tensors.at("subgoals") : torch::full({n}, -1, torch::kLong);
    if (vis.dim() != 2 || mem.dim() != 3 || mask.dim() != 2 || lang.dim() != 2 || mem.size(0) != n ||
        mask.size(0) != n || mask.size(1) != mem.size(1) || lang.size(0) != n || complete.numel() != n ||
        subgoals.numel() != n || episode.numel() != n)
      throw Error("its tensors disagree in size");
    const int64_t E = static_cast<int64_t>(d.episodes.size());
    for (int64_t i = 0; i < n; ++i) {
      const int64_t e = episode[i].item<int64_t>();
      if (e < 0 || e >= E) throw Error("row " + std::to_string(i) + " names episode " + std::to_string(e));
      d.vis.push_back(vis[i].to(torch::kFloat));
      d.memory.push_back(mem[i].to(torch::kFloat));
      d.memory_mask.push_back(mask[i].to(torch::kBool));
      d.lang.push_back(lang[i].to(torch::kFloat));
      d.complete.push_back(complete[i].item<int64_t>() != 0);
      d.subgoals.push_back(subgoals[i].item<int64_t>());
      d.episode.push_back(e);
    }
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  } catch (const std::exception& e) {
    throw Error(path + ": malformed gate-rollouts file (" + e.what() + ")");
  }
  return d;
}

std::map<std::string, double> gate_success(const GateRollouts& data, const at::Tensor& q, double tau,
                                           const std::vector<bool>& use_episode) {
  const int64_t n = data.size(), E = static_cast<int64_t>(data.episodes.size());
  if (q.dim() != 1 || q.size(0) != n) throw Error("gate_success: q must be [N] with one value per row");
  if (static_cast<int64_t>(use_episode.size()) != E) throw Error("gate_success: use_episode must have one entry per episode");
  const at::Tensor qc = q.to(torch::kCPU, torch::kFloat).contiguous();  // read on the host
  const float* qp = qc.data_ptr<float>();
  // Rows are in time order within an episode: the first one at or above τ is where the gate stops it.
  std::vector<int> verdict(E, -1);  // -1: not stopped yet; 0/1: stopped there, failed / succeeded
  for (int64_t i = 0; i < n; ++i) {
    const int64_t e = data.episode[i];
    if (verdict[e] < 0 && qp[i] >= tau) verdict[e] = data.complete[i] ? 1 : 0;
  }
  std::map<std::string, std::pair<int64_t, int64_t>> count;  // task → (successes, episodes)
  for (int64_t e = 0; e < E; ++e) {
    if (!use_episode[e]) continue;
    const bool ok = verdict[e] < 0 ? data.episodes[e].success_at_end : verdict[e] == 1;
    auto& c = count[data.episodes[e].task];
    c.first += ok;
    c.second += 1;
  }
  std::map<std::string, double> out;
  for (const auto& [task, c] : count) out[task] = static_cast<double>(c.first) / static_cast<double>(c.second);
  return out;
}

void GateRefineOptions::validate() const {
  if (steps <= 0) throw Error("gate refinement: steps must be positive, got " + std::to_string(steps));
  if (batch_size <= 0) throw Error("gate refinement: batch size must be positive, got " + std::to_string(batch_size));
  if (!(lr > 0) || !std::isfinite(lr)) throw Error("gate refinement: lr must be a positive number");
  if (!(val_fraction > 0 && val_fraction <= 0.5))
    throw Error("gate refinement: val_fraction must lie in (0, 0.5], got " + std::to_string(val_fraction));
  if (eval_every <= 0) throw Error("gate refinement: eval_every must be positive");
}

namespace {

struct Rows {
  at::Tensor vis, memory, mask, lang, label;  // [n, …], label [n] float
};

// Every row of the rollouts, stacked once.
Rows stack_rows(const GateRollouts& d) {
  std::vector<float> y(d.complete.begin(), d.complete.end());
  return {torch::stack(d.vis), torch::stack(d.memory), torch::stack(d.memory_mask), torch::stack(d.lang),
          torch::tensor(y)};
}

// The rows `idx` [n] (long) of r.
Rows pick(const Rows& r, const at::Tensor& idx) {
  return {r.vis.index_select(0, idx), r.memory.index_select(0, idx), r.mask.index_select(0, idx),
          r.lang.index_select(0, idx), r.label.index_select(0, idx)};
}

at::Tensor logits_of(memory::CueGate& gate, const Rows& r) {
  return gate(r.vis, r.memory, r.lang, r.mask).logits;
}

double bce(memory::CueGate& gate, const Rows& r) {
  torch::NoGradGuard no_grad;
  return torch::binary_cross_entropy_with_logits(logits_of(gate, r), r.label).item<double>();
}

// q [N] of every row, in row order.
at::Tensor all_q(memory::CueGate& gate, const Rows& all) {
  torch::NoGradGuard no_grad;
  return torch::sigmoid(logits_of(gate, all));
}

double mean_of(const std::map<std::string, double>& m) {
  double s = 0;
  for (const auto& [k, v] : m) s += v;
  return m.empty() ? 0.0 : s / static_cast<double>(m.size());
}

}  // namespace

GateRefineResult refine_cue_gate(memory::CueGate& gate, const GateRollouts& data, double tau_before,
                                 const GateRefineOptions& o) {
  o.validate();
  const int64_t E = static_cast<int64_t>(data.episodes.size());
  // Every k-th episode of each task is held out (episodes of a task need not be contiguous).
  const int64_t k = std::max<int64_t>(2, std::llround(1.0 / o.val_fraction));
  std::vector<bool> is_val(E, false);
  std::map<std::string, int64_t> seen;
  for (int64_t e = 0; e < E; ++e) is_val[e] = (seen[data.episodes[e].task]++ % k) == k - 1;
  std::vector<int64_t> train_idx, val_idx;
  for (int64_t i = 0; i < data.size(); ++i) (is_val[data.episode[i]] ? val_idx : train_idx).push_back(i);
  if (val_idx.empty() || train_idx.empty())
    throw Error("gate refinement: need at least " + std::to_string(k) + " episodes per task (" +
                std::to_string(E) + " given) so that some are held out");
  const Rows all = stack_rows(data);
  const Rows train = pick(all, torch::tensor(train_idx, torch::kLong)), val = pick(all, torch::tensor(val_idx, torch::kLong));
  const int64_t positives = static_cast<int64_t>(train.label.sum().item<double>());
  if (positives == 0 || positives == train.label.size(0))
    throw Error("gate refinement: the training rollouts have " + std::to_string(positives) + " complete rows of " +
                std::to_string(train.label.size(0)) +
                "; the gate needs both (more episodes, or tasks the policy completes)");

  GateRefineResult res;
  res.train_rows = train.label.size(0);
  res.val_rows = val.label.size(0);
  res.positives = positives;
  const auto before = gate_success(data, all_q(gate, all), tau_before, is_val);
  res.val_loss_before = bce(gate, val);

  auto snapshot = [&] {
    std::vector<at::Tensor> s;
    for (const auto& p : gate->parameters()) s.push_back(p.detach().clone());
    return s;
  };
  auto restore = [&](const std::vector<at::Tensor>& s) {
    torch::NoGradGuard no_grad;
    auto ps = gate->parameters();
    for (size_t i = 0; i < ps.size(); ++i) ps[i].copy_(s[i]);
  };
  std::vector<at::Tensor> best = snapshot();
  double best_val = res.val_loss_before;
  gate->train();
  for (auto& p : gate->parameters()) p.set_requires_grad(true);
  torch::optim::Adam opt(gate->parameters(), torch::optim::AdamOptions(o.lr));
  auto gen = at::detail::createCPUGenerator(o.seed ^ 0x6a09e667f3bcc909ULL);
  core::Progress bar("refine gate", o.steps, "step");
  double running = 0;
  std::string post;
  for (int64_t step = 1; step <= o.steps; ++step) {
    const at::Tensor idx = torch::randint(res.train_rows, {std::min(o.batch_size, res.train_rows)}, gen, torch::kLong);
    const Rows b = pick(train, idx);
    const at::Tensor loss = torch::binary_cross_entropy_with_logits(logits_of(gate, b), b.label);
    opt.zero_grad();
    loss.backward();
    opt.step();
    running += loss.item<double>();
    if (step % o.eval_every == 0 || step == o.steps) {
      const double v = bce(gate, val);
      const int64_t n = step % o.eval_every == 0 ? o.eval_every : step % o.eval_every;
      res.log.push_back({step, running / static_cast<double>(n), v});
      running = 0;
      if (v < best_val) {
        best_val = v;
        best = snapshot();
        res.best_step = step;
      }
      post = "val bce " + std::to_string(v);
    }
    bar.update(1, post);
  }
  bar.finish();
  restore(best);
  gate->eval();
  res.val_loss_after = best_val;

  // The threshold that serves the validation episodes best, averaged over tasks (ties: the one nearest 0.5).
  const at::Tensor q = all_q(gate, all);
  double best_score = -1;
  for (int i = 1; i <= 19; ++i) {
    const double tau = 0.05 * i;
    const double s = mean_of(gate_success(data, q, tau, is_val));
    if (s > best_score + 1e-12 || (std::abs(s - best_score) <= 1e-12 && std::abs(tau - 0.5) < std::abs(res.tau - 0.5))) {
      best_score = s;
      res.tau = tau;
    }
  }
  const auto after = gate_success(data, q, res.tau, is_val);
  for (const auto& [task, s] : before) {
    GateTaskScore t;
    t.task = task;
    for (int64_t e = 0; e < E; ++e) t.val_episodes += is_val[e] && data.episodes[e].task == task;
    t.success_before = s;
    t.success_after = after.at(task);
    res.tasks.push_back(t);
  }
  return res;
}

}  // namespace mvam::train
