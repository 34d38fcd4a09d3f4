// memoryvam bench memory: per-step latency of streaming vs full Recap recomputation (library: memory/recap_bench.h).
#include <cstdio>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "memoryvam/core/device.h"
#include "memoryvam/nn/packed_linear.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/memory/recap_bench.h"

namespace mvam::cli {

void add_bench_memory_command(CLI::App& app) {
  CLI::App* bench = bench_group(app);
  auto* cmd = bench->add_subcommand("memory", "Recap Compressor per-step latency: streaming vs full recomputation");
  auto opts = std::make_shared<PresetOptions>();
  auto bo = std::make_shared<memory::RecapBenchOptions>();
  auto json = std::make_shared<bool>(false);
  opts->add_to(cmd, "paper");
  cmd->add_option("--history", bo->history_lengths, "history lengths to measure")->capture_default_str();
  cmd->add_option("--repeats", bo->repeats, "timed steps per length and mode (median reported)")->capture_default_str();
  cmd->add_flag("--json", *json, "print JSON instead of a table");
  cmd->callback([opts, bo, json] {
    const core::Config cfg = opts->resolve();
    const auto mc = memory::MemoryConfig::from(cfg);
    bo->device = core::device_from_config(cfg);
    const auto rows = memory::bench_recap(mc, *bo);
    const auto peak = nn::measure_best_matmul_peak(bo->device);
    if (*json) {
      nlohmann::json out = nlohmann::json::array();
      for (const auto& r : rows)
        out.push_back({{"history", r.history}, {"full_ms", r.full_ms}, {"stream_ms", r.stream_ms},
                       {"speedup", r.speedup}, {"full_flops", r.full_flops}, {"stream_flops", r.stream_flops},
                       {"full_gflops_per_s", r.full_gflops}, {"stream_gflops_per_s", r.stream_gflops},
                       {"full_operators", r.full_ops}, {"stream_operators", r.stream_ops}});
      std::printf("%s\n", nlohmann::json{{"preset", opts->preset}, {"device", bo->device.str()},
                                         {"matmul_peak_gflops_per_s", peak.gflops},
                                         {"matmul_peak_size", peak.size}, {"rows", out}}.dump(2).c_str());
      return;
    }
    // Rates are put next to this machine's matmul rate, measured in the same run.
    std::printf("%s, matmul peak (%lldx%lld float32, the faster of libtorch's and packed_linear, measured now): "
                "%.1f GFLOP/s\n", bo->device.str().c_str(),
                static_cast<long long>(peak.size), static_cast<long long>(peak.size), peak.gflops);
    std::printf("%8s %10s %10s %8s %12s %12s %10s %10s %7s %7s %8s %8s\n", "history", "full ms", "stream ms",
                "speedup", "full MFLOP", "stream MFLOP", "full GF/s", "stream GF/s", "full %", "strm %", "full ops",
                "strm ops");
    for (const auto& r : rows)
      std::printf("%8lld %10.3f %10.3f %7.1fx %12.1f %12.1f %10.1f %10.1f %6.1f%% %6.1f%% %8lld %8lld\n",
                  static_cast<long long>(r.history), r.full_ms, r.stream_ms, r.speedup, r.full_flops / 1e6,
                  r.stream_flops / 1e6, r.full_gflops, r.stream_gflops, 100.0 * r.full_gflops / peak.gflops,
                  100.0 * r.stream_gflops / peak.gflops, static_cast<long long>(r.full_ops),
                  static_cast<long long>(r.stream_ops));
  });
}

}  // namespace mvam::cli
