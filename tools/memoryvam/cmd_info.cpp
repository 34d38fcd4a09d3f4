// memoryvam info: the resolved config of a preset (parameter counts per component are added by the model areas).
#include <cstdio>

#include "commands.h"

namespace mvam::cli {

void add_info_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("info", "show a preset's resolved config and parameter counts");
  auto opts = std::make_shared<PresetOptions>();
  opts->add_to(cmd);
  cmd->callback([opts] {
    auto cfg = opts->resolve();
    std::printf("%s", cfg.to_toml().c_str());
  });
}

}  // namespace mvam::cli
