// memoryvam eval-video: held-out video prediction of Stage 1 checkpoints, with vs without memory
// (eval/video_prediction.h).
#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/core/atomic_file.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/eval/video_prediction.h"

namespace mvam::cli {

void add_eval_video_command(CLI::App& app) {
  struct Args {
    std::vector<std::string> checkpoints, data;
    std::vector<int64_t> chunks{1, 2, 4, 8};
    int64_t windows = 2, batch = 8, steps = 0;
    uint64_t seed = 0;
    std::string out = "runs/eval_video";
  };
  auto a = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("eval-video", "held-out video prediction of Stage 1 checkpoints (memory vs none)");
  cmd->add_option("--checkpoint", a->checkpoints, "Stage 1 checkpoints to compare (repeatable)")
      ->required()->check(CLI::ExistingFile);
  cmd->add_option("--data", a->data, "held-out .hdf5 datasets or folders of them (not the training demos)")->required();
  cmd->add_option("--chunks", a->chunks, "rollout lengths in chunks of H_v frames")->delimiter(',')->capture_default_str();
  cmd->add_option("--windows", a->windows, "start steps per demo")->capture_default_str();
  cmd->add_option("--batch", a->batch, "clips sampled together")->capture_default_str();
  cmd->add_option("--steps", a->steps, "sampler steps per chunk (0: the preset's)")->capture_default_str();
  cmd->add_option("--seed", a->seed, "sampling noise seed (shared by all checkpoints)")->capture_default_str();
  cmd->add_option("--out", a->out, "output folder (video_prediction.md, .csv, .json)")->capture_default_str();
  cmd->callback([a] {
    eval::VideoPredictionOptions o;
    o.chunks(a->chunks).windows_per_demo(a->windows).batch_size(a->batch).num_steps(a->steps).seed(a->seed);
    const eval::Table t = eval::compare_video_prediction(a->checkpoints, a->data, o);
    core::make_dirs(a->out);
    eval::write_table(t, a->out, "video_prediction");
    fmt::print("{}\nresults: {}/video_prediction.md (.csv, .json)\n", eval::to_markdown(t), a->out);
  });
}

}  // namespace mvam::cli
