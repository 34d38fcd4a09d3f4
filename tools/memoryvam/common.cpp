#include "commands.h"

#include <cmath>
#include <string>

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

namespace {

// A validator from a predicate on the parsed value; the message names the accepted range and the value given.
CLI::Validator number_check(bool (*ok)(double), const std::string& what, const std::string& name) {
  return CLI::Validator(
      [ok, what](std::string& text) -> std::string {
        double v = 0;
        size_t used = 0;
        try {
          v = std::stod(text, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used != text.size() || !ok(v)) return "must be " + what + ", got '" + text + "'";
        return "";
      },
      what, name);
}

}  // namespace

const CLI::Validator& positive_number() {
  static const CLI::Validator v =
      number_check([](double x) { return std::isfinite(x) && x > 0; }, "a finite number > 0", "POSITIVE");
  return v;
}

const CLI::Validator& non_negative_number() {
  static const CLI::Validator v =
      number_check([](double x) { return std::isfinite(x) && x >= 0; }, "a finite number >= 0", "NON-NEGATIVE");
  return v;
}

const CLI::Validator& probability() {
  static const CLI::Validator v =
      number_check([](double x) { return std::isfinite(x) && x > 0 && x <= 1; }, "a number in (0, 1]", "PROBABILITY");
  return v;
}

}  // namespace mvam::cli
