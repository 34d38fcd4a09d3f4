// memoryvam train autoencoder|stage1|stage2: argument parsing only; the loops live in mvam::train.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "commands.h"
#include "memoryvam/core/matmul_peak.h"
#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/log.h"
#include "memoryvam/dist/launcher.h"
#include "memoryvam/dist/process_group.h"
#include "memoryvam/train/autoencoder_trainer.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/stage2.h"

namespace mvam::cli {

namespace {

/// Options every training subcommand shares.
struct TrainArgs {
  PresetOptions preset;
  std::vector<std::string> data;
  std::string out;
  std::string variant;
  int64_t max_steps = 0;
  double minutes = 0.0;
  int nproc = 1;
  double dist_timeout_s = 300.0;
  /// This process's ranks (null alone) and, on GPUs, its device; set by start().
  std::shared_ptr<dist::ProcessGroup> group;
  std::string device_override;
  void add_to(CLI::App* cmd, const std::string& default_out) {
    preset.add_to(cmd);
    out = default_out;
    cmd->add_option("--data", data, "dataset .hdf5 files or folders of them")->required();
    cmd->add_option("--out", out, "run folder (resumes when it has checkpoints)")->capture_default_str();
    cmd->add_option("--max-steps", max_steps, "stop after this many steps (default: the preset's)")
        ->check(positive_number());
    cmd->add_option("--minutes", minutes, "wall-clock budget of this invocation; checkpoints and stops when spent")
        ->check(positive_number());
    cmd->add_option("--nproc", nproc, "train as N data-parallel processes on this machine (batch sizes are per process)")
        ->check(CLI::Range(1, 1024));
    cmd->add_option("--dist-timeout", dist_timeout_s, "seconds a data-parallel rank waits for the others")
        ->check(positive_number())
        ->capture_default_str();
  }
  /// Starts the run: with --nproc N > 1 outside a launched world this process becomes the launcher of N ranks and
  /// returns false (the ranks did the work); under torchrun's or the launcher's environment it joins the world.
  /// Rank 0 alone logs to the run folder and prints results.
  bool start() {
    const core::Config cfg = config();  // a bad preset or --set fails here, once, before any rank starts
    core::device_from_config(cfg);      // so does a GPU that is not there, before anything is written
    core::precision_from_config(cfg);
    const dist::World w = dist::World::from_env();
    if (nproc > 1 && !w.distributed()) {
      const int code = dist::launch_local(dist::this_process_arguments(), nproc);
      if (code != 0) throw CLI::RuntimeError(code);
      return false;
    }
    if (w.distributed()) {
      if (nproc > 1 && nproc != w.size)
        throw mvam::Error("--nproc " + std::to_string(nproc) + " but WORLD_SIZE=" + std::to_string(w.size) +
                    "; give one or the other");
      dist::GroupOptions go;
      go.timeout = std::chrono::milliseconds(static_cast<int64_t>(dist_timeout_s * 1000));
      // On GPUs each rank takes the one its LOCAL_RANK names, and the gradients go through NCCL.
      const std::string device = cfg.get_or<std::string>("run.device", "cpu");
      if (device == "cuda") device_override = "cuda:" + std::to_string(w.local_rank);
      go.device = device.rfind("cuda", 0) == 0 ? "cuda" : "cpu";
      group = dist::ProcessGroup::connect(w, go);
    }
    if (w.is_writer()) {
      core::make_dirs(out);
      core::add_log_file(out + "/log.txt");
    } else {
      // The other ranks print warnings and errors only, marked with their rank.
      spdlog::default_logger()->set_pattern("[%H:%M:%S] rank " + std::to_string(w.rank) + " %^%l%$ %v");
      spdlog::set_level(spdlog::level::warn);
    }
    return true;
  }
  bool writer() const { return !group || group->rank() == 0; }
  core::Config config() const {
    core::Config cfg = preset.resolve();
    if (!variant.empty()) cfg.set("run.variant=\"" + variant + "\"");
    if (!device_override.empty()) cfg.set("run.device=\"" + device_override + "\"");
    return cfg;
  }
  train::RunBudget budget() const {
    train::RunBudget b;
    b.max_steps = max_steps;
    b.minutes = minutes;
    b.group = group;
    return b;
  }

  /// What the Stage 1 and Stage 2 commands add: the file they start from (required) and --variant.
  std::string input;
  void add_stage_options(CLI::App* cmd, const std::string& input_flag, const std::string& input_help) {
    cmd->add_option(input_flag, input, input_help)->required();
    cmd->add_option("--variant", variant, "none, pathway1, pathway2 or full (default: the preset's run.variant)");
  }
};

}  // namespace

void add_train_command(CLI::App& app) {
  auto* train = app.add_subcommand("train", "train the autoencoder, Stage 1 (video + memory) or Stage 2 (actions)");
  train->require_subcommand(1);

  // train autoencoder
  {
    auto* cmd = train->add_subcommand("autoencoder", "train the KL image autoencoder on dataset frames, then freeze it");
    auto a = std::make_shared<TrainArgs>();
    a->add_to(cmd, "runs/autoencoder");
    cmd->callback([a] {
      if (!a->start()) return;
      auto r = train::run_autoencoder_training(a->config(), train::expand_dataset_paths(a->data), a->out, a->budget());
      if (a->writer())
        std::printf("autoencoder: %s (steps %lld, reconstruction MSE %.5f, latent scale %.4f)\n", r.weights_path.c_str(),
                  static_cast<long long>(r.summary.end_step), r.eval_recon_mse, r.latent_scale);
    });
  }

  // train stage1
  {
    auto* cmd = train->add_subcommand("stage1", "Stage 1: video loss + recon + eos; memoryless run, then warm-started memory run");
    auto a = std::make_shared<TrainArgs>();
    a->add_to(cmd, "runs/stage1");
    a->add_stage_options(cmd, "--autoencoder", "autoencoder weights from `train autoencoder`");
    auto flops = std::make_shared<bool>(false);
    cmd->add_flag("--count-flops", *flops, "count the FLOPs of a training step of each phase and report GFLOP/s");
    cmd->callback([a, flops] {
      if (!a->start()) return;
      train::RunBudget budget = a->budget();
      budget.count_flops = *flops;
      auto r = train::run_stage1(a->config(), train::expand_dataset_paths(a->data), a->input, a->out, budget);
      if (!a->writer()) return;
      std::printf("stage1: memoryless %s\nstage1: final %s\n", r.memoryless_checkpoint.c_str(), r.final_checkpoint.c_str());
      // Throughput of the steps this invocation took, and what share of this machine's matmul rate that is.
      const double peak = *flops ? core::measure_matmul_peak().gflops : 0.0;
      auto report = [peak](const char* phase, const train::TrainSummary& s, const train::StepFlops& f, int64_t batch) {
        if (s.losses.empty()) return;
        const double steps_per_s = static_cast<double>(s.losses.size()) / s.seconds;
        std::printf("stage1 %s: %zu steps in %.1f s, %.2f samples/s", phase, s.losses.size(), s.seconds,
                    s.samples_per_second);
        if (f.step > 0)
          std::printf(", %.3f GFLOP/step (forward %.3f, feature pass %.3f), %.2f GFLOP/s = %.1f%% of the %.0f GFLOP/s "
                      "measured for a 1024² matmul",
                      f.step / 1e9, f.forward / 1e9, f.feature_pass / 1e9, f.step * steps_per_s / 1e9,
                      100.0 * f.step * steps_per_s / (peak * 1e9), peak);
        std::printf(" (batch %lld)\n", static_cast<long long>(batch));
      };
      const int64_t batch = train::Stage1Options::from(a->config()).batch_size;
      report("memoryless", r.memoryless, r.memoryless_flops, batch);
      report("memory", r.memory, r.memory_flops, batch);
    });
  }

  // train stage2
  {
    auto* cmd = train->add_subcommand("stage2", "Stage 2: frozen backbone, train memory + action decoder on the action loss");
    auto a = std::make_shared<TrainArgs>();
    a->add_to(cmd, "runs/stage2");
    a->add_stage_options(cmd, "--stage1", "Stage 1 checkpoint, or a Stage 1 run folder");
    cmd->callback([a] {
      if (!a->start()) return;
      core::Config cfg = a->config();
      const std::string ckpt = train::resolve_stage1_checkpoint(a->input, cfg);
      auto r = train::run_stage2(cfg, train::expand_dataset_paths(a->data), ckpt, a->out, a->budget());
      if (a->writer())
        std::printf("stage2: %s (steps %lld, loss %.4f)\n", r.last_checkpoint.c_str(), static_cast<long long>(r.end_step),
                  r.last_loss);
    });
  }
}

}  // namespace mvam::cli
