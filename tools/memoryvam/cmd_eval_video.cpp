// memoryvam eval-video: held-out video prediction of Stage 1 checkpoints, with vs without memory
// (eval/video_prediction.h), and Table 3c, the stop ratio on the video they generate (eval/generated_stop_ratio.h).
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
    std::string out = "runs/eval_video", lpips_weights, fvd_network, device = "cpu";
    int64_t fvd_size = 224;
    bool no_stop_ratio = false;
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
  cmd->add_option("--lpips-weights", a->lpips_weights, "AlexNet LPIPS weights (.safetensors); without: LPIPS skipped")
      ->check(CLI::ExistingFile);
  cmd->add_option("--fvd-network", a->fvd_network, "TorchScript video feature network, e.g. I3D; without: FVD skipped")
      ->check(CLI::ExistingFile);
  cmd->add_option("--fvd-size", a->fvd_size, "frame side the FVD network reads (0: as decoded)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  cmd->add_flag("--no-stop-ratio", a->no_stop_ratio, "skip the stop ratio on generated video (Table 3c)");
  cmd->add_option("--device", a->device, "where the models run: cpu, cuda or cuda:N (clips and scores stay on the CPU)")
      ->capture_default_str();
  cmd->add_option("--out", a->out, "output folder (video_prediction.md, stop_ratio_generated.md; .csv, .json)")
      ->capture_default_str();
  cmd->callback([a] {
    eval::VideoPredictionOptions o;
    o.chunks(a->chunks).windows_per_demo(a->windows).batch_size(a->batch).num_steps(a->steps).seed(a->seed);
    o.lpips_weights(a->lpips_weights).fvd_network(a->fvd_network).fvd_size(a->fvd_size).stop_ratio(!a->no_stop_ratio);
    o.device(a->device);
    o.validate();  // a GPU that is not there fails here, by name, before any checkpoint or dataset is read
    const eval::VideoEvaluation e = eval::compare_video_prediction(a->checkpoints, a->data, o);
    core::make_dirs(a->out);
    eval::write_table(e.prediction, a->out, "video_prediction");
    fmt::print("{}\nresults: {}/video_prediction.md (.csv, .json)\n", eval::to_markdown(e.prediction), a->out);
    if (e.stop_ratio) {
      eval::write_table(*e.stop_ratio, a->out, "stop_ratio_generated");
      fmt::print("\n{}\nresults: {}/stop_ratio_generated.md (.csv, .json)\n", eval::to_markdown(*e.stop_ratio), a->out);
    }
  });
}

}  // namespace mvam::cli
