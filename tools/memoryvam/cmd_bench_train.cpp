// memoryvam bench train: where a Stage 1 and a Stage 2 step spend their time (library: train/train_bench.h).
#include <cstdio>
#include <filesystem>

#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#ifdef MVAM_WITH_SIM
#include "memoryvam/collect/demonstrations.h"
#endif
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/nn/packed_linear.h"
#include "memoryvam/train/train_bench.h"
#include "memoryvam/train/training_data.h"

namespace mvam::cli {

void add_bench_train_command(CLI::App& app) {
  CLI::App* bench = bench_group(app);
  auto* cmd = bench->add_subcommand("train", "time of one Stage 1 and one Stage 2 step: forward by component, "
                                             "backward, optimizer; GFLOP/s against the matmul peak");
  auto opts = std::make_shared<PresetOptions>();
  auto bo = std::make_shared<train::TrainBenchOptions>();
  auto data = std::make_shared<std::vector<std::string>>();
  auto json = std::make_shared<bool>(false);
  opts->add_to(cmd, "small");
  cmd->add_option("--data", *data, "datasets or folders (default: 2 fresh bowl_x3 demonstrations in a temporary folder)");
  cmd->add_option("--stages", bo->stages, "stage1, stage2")->delimiter(',')->capture_default_str();
  cmd->add_option("--variants", bo->variants, "memory variants")->delimiter(',')->capture_default_str();
  cmd->add_option("--threads", bo->threads, "intra-op thread counts to compare")->delimiter(',')->capture_default_str();
  cmd->add_option("--steps", bo->steps, "timed steps per row (medians)")->capture_default_str();
  cmd->add_option("--warmup", bo->warmup, "untimed steps first")->capture_default_str();
  cmd->add_flag("--json", *json, "print JSON instead of a table");
  cmd->callback([opts, bo, data, json] {
    bo->validate();
    const core::Config cfg = opts->resolve();
    // Without --data: a small dataset of real membench frames, removed afterwards.
    std::filesystem::path scratch;
    std::vector<std::string> files = *data;
    if (files.empty()) {
#ifdef MVAM_WITH_SIM
      scratch = std::filesystem::temp_directory_path() / fmt::format("mvam_bench_train.{}", getpid());
      std::filesystem::create_directories(scratch);
      collect::CollectOptions co;
      co.episodes = 2;
      co.resolution = static_cast<int>(cfg.get_or<int64_t>("sim.resolution", 64));
      files.push_back((scratch / "bowl_x3.hdf5").string());
      collect::collect_demonstrations("bowl_x3", files[0], co);
#else
      throw mvam::Error("bench train: this build has no simulator to make data with (-DMVAM_WITH_SIM=OFF); give --data");
#endif
    } else {
      files = train::expand_dataset_paths(files);
    }
    std::vector<train::TrainBenchRow> rows;
    try {
      rows = train::bench_training(cfg, files, *bo);
    } catch (...) {
      if (!scratch.empty()) std::filesystem::remove_all(scratch);
      throw;
    }
    if (!scratch.empty()) std::filesystem::remove_all(scratch);
    const c10::Device device = core::device_from_config(cfg);
    const auto peak = nn::measure_best_matmul_peak(device);
    if (*json) {
      nlohmann::json out = nlohmann::json::array();
      for (const auto& r : rows) {
        const auto& p = r.profile;
        out.push_back({{"stage", r.stage}, {"variant", r.variant}, {"threads", r.threads}, {"samples", p.samples},
                       {"step_ms", p.step_ms}, {"forward_ms", p.forward_ms}, {"backward_ms", p.backward_ms},
                       {"optimizer_ms", p.optimizer_ms}, {"forward_components_ms", p.components},
                       {"forward_gflop", p.forward_gflop}, {"forward_gflops_per_s", p.forward_gflops}});
      }
      std::printf("%s\n", nlohmann::json{{"preset", opts->preset}, {"matmul_peak_gflops_per_s", peak.gflops},
                                         {"steps", bo->steps}, {"rows", out}}.dump(2).c_str());
      return;
    }
    std::printf("matmul peak (%lldx%lld float32, the faster of libtorch's and packed_linear, measured now): %.1f "
                "GFLOP/s; medians of %lld steps (ms)\n",
                static_cast<long long>(peak.size), static_cast<long long>(peak.size), peak.gflops,
                static_cast<long long>(bo->steps));
    std::printf("%-7s %-8s %3s %6s %8s | %8s %7s %7s %8s %7s %7s | %8s %9s | %8s %9s %6s\n", "stage", "variant", "thr",
                "batch", "step", "forward", "data", "memory", "backbone", "decoder", "other", "backward", "optimizer",
                "fwd GF", "fwd GF/s", "% peak");
    for (const auto& r : rows) {
      const auto& p = r.profile;
      auto part = [&](const char* k) { return p.components.count(k) ? p.components.at(k) : 0.0; };
      std::printf("%-7s %-8s %3lld %6lld %8.1f | %8.1f %7.1f %7.1f %8.1f %7.1f %7.1f | %8.1f %9.1f | %8.2f %9.1f %5.1f%%\n",
                  r.stage.c_str(), r.variant.c_str(), static_cast<long long>(r.threads),
                  static_cast<long long>(p.samples), p.step_ms, p.forward_ms, part(train::kScopeData),
                  part(train::kScopeMemory), part(train::kScopeBackbone), part(train::kScopeDecoder), part("other"),
                  p.backward_ms, p.optimizer_ms, p.forward_gflop, p.forward_gflops, 100.0 * p.forward_gflops / peak.gflops);
    }
  });
}

}  // namespace mvam::cli
