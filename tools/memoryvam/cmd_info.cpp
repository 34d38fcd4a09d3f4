// memoryvam info: the resolved config of a preset and parameter counts per component (from the model areas).
#include <cstdio>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "memoryvam/backbone/clip_encoders.h"
#include "memoryvam/backbone/video_backbone.h"
#include "memoryvam/memory/memory_config.h"

namespace mvam::cli {

void add_info_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("info", "show a preset's resolved config and parameter counts");
  auto opts = std::make_shared<PresetOptions>();
  auto json = std::make_shared<bool>(false);
  opts->add_to(cmd);
  cmd->add_flag("--json", *json, "print the parameter counts as JSON");
  cmd->callback([opts, json] {
    auto cfg = opts->resolve();
    // Each model area appends "<area>.<component>" counts.
    std::vector<std::pair<std::string, int64_t>> counts;
    for (const auto& c : memory::parameter_counts(memory::MemoryConfig::from(cfg))) counts.push_back(c);
    for (const auto& c : backbone::parameter_counts(cfg)) counts.push_back(c);
    if (*json) {
      nlohmann::json params = nlohmann::json::object();
      for (const auto& [name, n] : counts) params[name] = n;
      std::printf("%s\n", nlohmann::json{{"preset", opts->preset},
                                          {"parameters", params},
                                          {"encoder_problems", backbone::clip_setting_problems(cfg)}}
                                .dump(2)
                                .c_str());
      return;
    }
    std::printf("%s", cfg.to_toml().c_str());
    std::printf("\n# parameters\n");
    for (const auto& [name, n] : counts) std::printf("# %-24s %12lld\n", name.c_str(), static_cast<long long>(n));
    // The frozen encoders are not counted above; say which they are and whether their files are set.
    std::printf("\n# encoders: frame %s, text %s\n", cfg.get_or<std::string>("frame_encoder.kind", "").c_str(),
                cfg.get_or<std::string>("text_encoder.kind", "").c_str());
    for (const auto& p : backbone::clip_setting_problems(cfg)) std::printf("# missing: %s\n", p.c_str());
  });
}

}  // namespace mvam::cli
