#include "commands.h"

namespace mvam::cli {

void PresetOptions::add_to(CLI::App* cmd, const std::string& default_preset) {
  preset = default_preset;
  cmd->add_option("--preset", preset, "config preset (tiny, small, paper) or a .toml file")->capture_default_str();
  cmd->add_option("--set", overrides, "override a config value, e.g. --set recap.num_layers=2 (repeatable)");
}

core::Config PresetOptions::resolve() const {
  core::Config cfg = core::Config::load_preset(preset);
  for (const auto& o : overrides) cfg.set(o);
  return cfg;
}

CLI::App* bench_group(CLI::App& app) {
  for (auto* s : app.get_subcommands([](CLI::App* a) { return a->get_name() == "bench"; })) return s;
  auto* bench = app.add_subcommand("bench", "benchmarks");
  bench->require_subcommand(1);
  return bench;
}

}  // namespace mvam::cli
