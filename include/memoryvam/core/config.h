#pragma once
// Run configuration: a TOML preset (configs/{tiny,small,paper}.toml) plus command-line overrides.
//
//   auto cfg = mvam::core::Config::load_preset("small");
//   cfg.set("recap.num_layers=2");                 // the key must exist in the preset, the type must fit
//   int64_t L = cfg.get<int64_t>("recap.num_layers");
//   cfg.write(run_dir + "/config.toml");           // every run writes its resolved config
//
// Each model turns its section into its own validated options struct (DESIGN.md convention 4); this class only
// stores values and reports missing keys and type errors by their dotted name.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace mvam::core {

class Config {
 public:
  Config();
  /// A preset name ("tiny", "small", "paper") looked up in the config folders, or a path to a .toml file.
  static Config load_preset(const std::string& name_or_path);
  /// Parses TOML text; `origin` names it in errors.
  static Config from_string(const std::string& toml_text, const std::string& origin);
  /// Folders searched for presets: $MVAM_CONFIG_DIR, then the source tree's configs/.
  static std::vector<std::string> preset_dirs();

  /// Applies "dotted.key=value"; value is parsed as TOML (2, 0.5, true, "text", [1, 2]) or else taken as a string.
  /// Unknown keys are rejected (typo protection) unless `allow_new`; a value of another type is rejected.
  void set(const std::string& assignment, bool allow_new = false);
  bool has(const std::string& key) const;

  template <typename T>
  T get(const std::string& key) const;
  template <typename T>
  T get_or(const std::string& key, T fallback) const {
    return has(key) ? get<T>(key) : fallback;
  }

  /// The preset's name (or the file it came from).
  const std::string& name() const { return name_; }
  std::string to_toml() const;
  /// Writes the resolved config atomically.
  void write(const std::string& path) const;

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
  std::string name_;
};

template <> int64_t Config::get<int64_t>(const std::string& key) const;
template <> double Config::get<double>(const std::string& key) const;
template <> bool Config::get<bool>(const std::string& key) const;
template <> std::string Config::get<std::string>(const std::string& key) const;
template <> std::vector<int64_t> Config::get<std::vector<int64_t>>(const std::string& key) const;
template <> std::vector<double> Config::get<std::vector<double>>(const std::string& key) const;
template <> std::vector<std::string> Config::get<std::vector<std::string>>(const std::string& key) const;

}  // namespace mvam::core
