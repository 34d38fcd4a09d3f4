// memoryvam eval-gate: the Cue Gate of a Stage 2 checkpoint on recorded demonstrations, as recorded and slowed
// down (eval/gate_replay.h): gate timing without needing a policy that completes tasks.
#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/core/atomic_file.h"
#include "memoryvam/eval/completion_timing_table.h"
#include "memoryvam/eval/gate_replay.h"
#include "memoryvam/eval/rollout_result.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/train/training_data.h"

namespace mvam::cli {

void add_eval_gate_command(CLI::App& app) {
  struct Args {
    std::string checkpoint, out = "runs/eval_gate";
    std::vector<std::string> data, overrides;
    std::vector<int64_t> slowdowns{1, 2};
    std::vector<double> thresholds{0.5, 0.9};
  };
  auto a = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("eval-gate", "Cue Gate timing of a Stage 2 checkpoint on recorded demonstrations");
  cmd->add_option("--checkpoint", a->checkpoint, "Stage 2 checkpoint with memory (.safetensors)")
      ->required()->check(CLI::ExistingFile);
  cmd->add_option("--data", a->data, "held-out .hdf5 datasets or folders of them")->required();
  cmd->add_option("--slowdown", a->slowdowns, "replay speeds: every frame shown k times")
      ->delimiter(',')->capture_default_str()->check(positive_number());
  cmd->add_option("--thresholds", a->thresholds, "q thresholds")->delimiter(',')->capture_default_str()
      ->check(probability());
  cmd->add_option("--out", a->out, "output folder (gate_replay.md, .csv, .json; episodes_x<k>.json)")
      ->capture_default_str();
  cmd->add_option("--set", a->overrides, "runtime override: policy.replan_every, cue_gate.tau or run.device");
  cmd->callback([a] {
    policy::Policy pol = policy::Policy::load(a->checkpoint, a->overrides);
    const auto files = train::expand_dataset_paths(a->data);
    std::vector<std::pair<std::string, std::vector<metrics::EpisodeResult>>> rows;
    for (int64_t k : a->slowdowns)
      rows.emplace_back(k == 1 ? "as recorded" : fmt::format("{}x slower", k), eval::replay_gate(pol, files, k));
    // Nothing is written until every replay has run.
    core::make_dirs(a->out);
    for (size_t i = 0; i < rows.size(); ++i)
      eval::write_episodes_json(fmt::format("{}/episodes_x{}.json", a->out, a->slowdowns[i]), rows[i].second);
    const eval::Table t = eval::completion_timing_table(rows, a->thresholds, "Cue Gate on recorded demonstrations");
    eval::write_table(t, a->out, "gate_replay");
    fmt::print("{}\nresults: {}/gate_replay.md (.csv, .json)\n", eval::to_markdown(t), a->out);
  });
}

}  // namespace mvam::cli
