#pragma once
// Refining the Cue Gate on the policy's own rollouts (our addition; the paper trains the gate on demonstrations
// only). Stage 2 teaches the gate "done" from the last frames of clean expert episodes; in closed loop the policy
// reaches states no demonstration shows as unfinished (after the first cycle of a ×3 task the scene looks like the
// end of a ×1 task) and the gate fires there. Rollouts with the gate recorded but never stopping give, at every
// replan, what the gate read and the environment's verdict (task complete or not). Only the gate's weights are
// trained on them: actions, memory and backbone stay as they were, so every rollout — and every evaluation
// episode — runs the same with the refined gate, and the stop the refined gate would make can be scored on
// held-out rollouts exactly (gate_success).
//
//   train::GateRollouts data;
//   eval::run_rollouts(policy, "bowl_x3", opts, nullptr, &data);        // opts.gate_stops = false (eval/rollout.h)
//   auto r = train::refine_cue_gate(policy.model()->cue_gate, data, {}); // r.tau: the validation-best threshold
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/policy/policy.h"

namespace mvam::train {

/// One rollout episode behind a set of gate samples.
struct GateEpisode {
  std::string task;
  int64_t seed = 0;
  /// The environment's verdict when the episode ended without a gate stop (t_max, or failure).
  bool success_at_end = false;
};

/// Gate samples of closed-loop rollouts: one row per replan of a running episode.
struct GateRollouts {
  /// The checkpoint whose policy made the rollouts (the gate's inputs depend on its weights).
  std::string source;
  std::vector<GateEpisode> episodes;
  /// Per row: the gate's inputs (vis [d_vis], memory [K, d], memory_mask [K] bool, lang [d_lang]), whether the task
  /// was complete when the gate read them, how many subgoals had counted (-1 in files written before it was
  /// recorded), and the row's episode (index into `episodes`), in time order.
  std::vector<at::Tensor> vis, memory, memory_mask, lang;
  std::vector<bool> complete;
  std::vector<int64_t> subgoals;
  std::vector<int64_t> episode;

  /// Appends row `b` of one replan's gate inputs (copied out of inference mode).
  void add(const policy::GateInputs& inputs, int64_t b, bool is_complete, int64_t subgoals_done, int64_t episode_index);
  int64_t size() const { return static_cast<int64_t>(complete.size()); }
};

/// One safetensors file: the rows stacked (vis, memory, memory_mask, lang, complete, subgoals, episode) and the episodes as
/// JSON in the metadata, with `source`, so a refinement of the same checkpoint can be rerun without new rollouts.
void save_gate_rollouts(const std::string& path, const GateRollouts& data);
/// Reads a file written by save_gate_rollouts; throws mvam::Error naming the file when it is another kind of file
/// or its tensors disagree in size.
GateRollouts load_gate_rollouts(const std::string& path);

/// Per task: the success rate the gate's first firing (q ≥ tau at a replan) would give — complete at that row —
/// or, when it never fires, the episode's success_at_end. `q` [N] holds the gate's output per row; only episodes
/// with `use_episode[e]` count. Exact for rollouts whose actions do not depend on the gate.
std::map<std::string, double> gate_success(const GateRollouts& data, const at::Tensor& q, double tau,
                                           const std::vector<bool>& use_episode);

struct GateRefineOptions {
  int64_t steps = 2000;
  int64_t batch_size = 256;
  double lr = 1e-3;
  /// Every k-th episode of each task (k = round(1 / val_fraction)) is held out: for the best step and τ.
  double val_fraction = 0.2;
  /// Validation loss every this many steps; the best state is kept.
  int64_t eval_every = 100;
  uint64_t seed = 0;
  void validate() const;
};

/// One line of the refinement's metrics (metrics.jsonl).
struct GateRefineLog {
  int64_t step = 0;
  double train_loss = 0, val_loss = 0;
};

/// Per task on the validation episodes: success with the gate before (its own τ) and after (the chosen τ).
struct GateTaskScore {
  std::string task;
  int64_t val_episodes = 0;
  double success_before = 0, success_after = 0;
};

struct GateRefineResult {
  /// τ that maximises the validation episodes' mean success over tasks (searched over 0.05 … 0.95).
  double tau = 0.5;
  int64_t best_step = 0;
  double val_loss_before = 0, val_loss_after = 0;
  int64_t train_rows = 0, val_rows = 0, positives = 0;
  std::vector<GateTaskScore> tasks;
  std::vector<GateRefineLog> log;
};

/// Trains `gate` (in place; the best validation state is kept) on `data` with binary cross-entropy against
/// `complete`. `tau_before` is the threshold the gate ran with (for the "before" scores). Throws mvam::Error when
/// the data has no validation episode, no positive or no negative row.
GateRefineResult refine_cue_gate(memory::CueGate& gate, const GateRollouts& data, double tau_before,
                                 const GateRefineOptions& options = {});

}  // namespace mvam::train
