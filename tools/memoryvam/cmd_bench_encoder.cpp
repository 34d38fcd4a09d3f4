// memoryvam bench encoder: ms per frame of CLIP ViT-B/32 and the built-in frame encoder (backbone/encoder_bench.h).
#include <cstdio>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "memoryvam/backbone/encoder_bench.h"

namespace mvam::cli {

void add_bench_encoder_command(CLI::App& app) {
  CLI::App* bench = bench_group(app);
  auto* cmd = bench->add_subcommand("encoder", "frame encoder cost per frame: CLIP ViT-B/32 (random weights) and random_conv");
  auto bo = std::make_shared<backbone::EncoderBenchOptions>();
  auto json = std::make_shared<bool>(false);
  cmd->add_option("--batch", bo->batches, "batch sizes to measure")->capture_default_str();
  cmd->add_option("--repeats", bo->repeats, "timed calls per row (median reported)")
      ->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--frame-size", bo->frame_size, "side of the uint8 input frames")->capture_default_str();
  cmd->add_flag("--json", *json, "print JSON instead of a table");
  cmd->callback([bo, json] {
    const auto rows = backbone::bench_encoders(*bo);
    if (*json) {
      nlohmann::json out = nlohmann::json::array();
      for (const auto& r : rows)
        out.push_back({{"encoder", r.encoder}, {"batch", r.batch}, {"ms_per_call", r.ms_per_call},
                       {"ms_per_frame", r.ms_per_frame}, {"flops_per_frame", r.flops_per_frame},
                       {"gflops_per_s", r.gflops_per_s}});
      std::printf("%s\n", nlohmann::json{{"frame_size", bo->frame_size}, {"rows", out}}.dump(2).c_str());
      return;
    }
    std::printf("%-26s %6s %12s %12s %12s %10s\n", "encoder", "batch", "ms / call", "ms / frame", "GFLOP/frame",
                "GFLOP/s");
    for (const auto& r : rows)
      std::printf("%-26s %6lld %12.2f %12.2f %12.2f %10.1f\n", r.encoder.c_str(), static_cast<long long>(r.batch),
                  r.ms_per_call, r.ms_per_frame, r.flops_per_frame / 1e9, r.gflops_per_s);
  });
}

}  // namespace mvam::cli
