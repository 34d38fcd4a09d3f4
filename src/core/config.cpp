#include "memoryvam/core/config.h"

#include <cstdlib>
#include <algorithm>
#include <filesystem>
#include <map>
#include <sstream>

#include <toml++/toml.h>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"

namespace mvam::core {

namespace fs = std::filesystem;

struct Config::Impl {
  toml::table table;
};

Config::Config() : impl_(std::make_shared<Impl>()) {}

std::vector<std::string> Config::preset_dirs() {
  std::vector<std::string> dirs;
  if (const char* env = std::getenv("MVAM_CONFIG_DIR")) dirs.emplace_back(env);
  dirs.emplace_back(std::string(MVAM_SOURCE_DIR) + "/configs");
  return dirs;
}

Config Config::from_string(const std::string& text, const std::string& origin) {
  Config c;
  try {
    c.impl_->table = toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    std::ostringstream s;
    s << origin << ":" << e.source().begin.line << ": invalid TOML: " << e.description();
    throw Error(s.str());
  }
  c.name_ = origin;
  return c;
}

namespace {

// Leaf keys of a table (dotted) with their TOML type names; arrays are leaves.
void collect_leaves(const toml::table& t, const std::string& prefix, std::map<std::string, std::string>& out) {
  for (const auto& [k, v] : t) {
    const std::string key = prefix + std::string(k.str());
    if (const auto* sub = v.as_table())
      collect_leaves(*sub, key + ".", out);
    else
      out[key] = [](const toml::node& n) {
        std::ostringstream s;
        s << n.type();
        return s.str();
      }(v);
  }
}

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diag = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] != b[j - 1])});
      diag = up;
    }
  }
  return row[b.size()];
}

// A preset file outside the built-in ones is held to the keys and types the built-in presets define, as --set is:
// a misspelt or unknown key would otherwise be ignored and its setting keep the default.
void check_against_builtin_presets(const toml::table& table, const std::string& path) {
  std::map<std::string, std::string> schema;
  for (const char* name : {"tiny", "small", "paper"}) {
    const std::string builtin = std::string(MVAM_SOURCE_DIR) + "/configs/" + name + ".toml";
    collect_leaves(toml::parse(read_file(builtin), builtin), "", schema);
  }
  std::map<std::string, std::string> keys;
  collect_leaves(table, "", keys);
  for (const auto& [key, type] : keys) {
    const auto it = schema.find(key);
    if (it == schema.end()) {
      std::string best;
      size_t best_d = 3;
      for (const auto& [known, t] : schema)
        if (const size_t d = edit_distance(key, known); d < best_d) best_d = d, best = known;
      throw Error(path + ": unknown key '" + key + "' (no built-in preset has it" +
                  (best.empty() ? std::string("; the keys are those of configs/small.toml)")
                                : "; did you mean '" + best + "'?)"));
    }
    if (type != it->second && !(it->second == "floating-point" && type == "integer"))
      throw Error(path + ": '" + key + "' is a " + type + " value; the built-in presets make it " + it->second);
  }
}

}  // namespace

Config Config::load_preset(const std::string& name_or_path) {
  std::string path;
  if (name_or_path.size() > 5 && name_or_path.substr(name_or_path.size() - 5) == ".toml") {
    path = name_or_path;
  } else {
    for (const auto& d : preset_dirs())
      if (fs::exists(d + "/" + name_or_path + ".toml")) {
        path = d + "/" + name_or_path + ".toml";
        break;
      }
    if (path.empty())
      throw Error("unknown preset '" + name_or_path + "': use tiny, small or paper, or a path to a .toml file");
  }
  Config c = from_string(read_file(path), path);
  c.name_ = name_or_path;
  std::error_code ec;
  const bool builtin = fs::equivalent(fs::path(path).parent_path(), std::string(MVAM_SOURCE_DIR) + "/configs", ec);
  if (!builtin) check_against_builtin_presets(c.impl_->table, path);
  return c;
}

namespace {

// Finds the node for a dotted key, or nullptr.
const toml::node* find(const toml::table& t, const std::string& key) {
  return t.at_path(key).node();
}

std::string type_name(const toml::node& n) {
  std::ostringstream s;
  s << n.type();
  return s.str();
}

}  // namespace

bool Config::has(const std::string& key) const { return find(impl_->table, key) != nullptr; }

void Config::set(const std::string& assignment, bool allow_new) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw Error("--set '" + assignment + "': expected key=value, e.g. --set recap.num_layers=2");
  // Copy on write: copies of a Config share storage until one of them changes.
  if (impl_.use_count() > 1) impl_ = std::make_shared<Impl>(*impl_);
  const std::string key = assignment.substr(0, eq);
  const std::string raw = assignment.substr(eq + 1);

  // Parse the value as TOML; anything that is not a TOML value is a bare string.
  toml::table parsed;
  try {
    parsed = toml::parse("v = " + raw);
  } catch (const toml::parse_error&) {
    parsed = toml::table{{"v", raw}};
  }
  toml::node& value = *parsed.get("v");

  const toml::node* existing = find(impl_->table, key);
  if (!existing && !allow_new)
    throw Error("--set " + key + ": no such key in preset '" + name_ + "' (see the preset file for valid keys)");
  if (existing && existing->type() != value.type() &&
      !(existing->is_floating_point() && value.is_integer()))
    throw Error("--set " + key + ": expected a " + type_name(*existing) + ", got '" + raw + "'");

  // Walk/create the parent tables, then insert or replace.
  toml::table* t = &impl_->table;
  std::string rest = key;
  for (auto dot = rest.find('.'); dot != std::string::npos; dot = rest.find('.')) {
    const std::string part = rest.substr(0, dot);
    rest = rest.substr(dot + 1);
    if (!t->contains(part)) t->insert(part, toml::table{});
    t = t->get_as<toml::table>(part);
    if (!t) throw Error("--set " + key + ": '" + part + "' is a value, not a section");
  }
  if (existing && existing->is_floating_point() && value.is_integer())
    t->insert_or_assign(rest, static_cast<double>(value.as_integer()->get()));
  else
    t->insert_or_assign(rest, std::move(value));
}

#define MVAM_CONFIG_NODE(key)                                                                          \
  const toml::node* n = find(impl_->table, key);                                                       \
  if (!n) throw Error("config '" + name_ + "': missing key '" + key + "' (add it to the preset file)");

template <>
int64_t Config::get<int64_t>(const std::string& key) const {
  MVAM_CONFIG_NODE(key);
  if (auto v = n->value<int64_t>(); v && n->is_integer()) return *v;
  throw Error("config '" + name_ + "': '" + key + "' must be an integer, it is a " + type_name(*n));
}

template <>
double Config::get<double>(const std::string& key) const {
  MVAM_CONFIG_NODE(key);
  if (n->is_number()) return *n->value<double>();
  throw Error("config '" + name_ + "': '" + key + "' must be a number, it is a " + type_name(*n));
}

template <>
bool Config::get<bool>(const std::string& key) const {
  MVAM_CONFIG_NODE(key);
  if (n->is_boolean()) return *n->value<bool>();
  throw Error("config '" + name_ + "': '" + key + "' must be true or false, it is a " + type_name(*n));
}

template <>
std::string Config::get<std::string>(const std::string& key) const {
  MVAM_CONFIG_NODE(key);
  if (n->is_string()) return *n->value<std::string>();
  throw Error("config '" + name_ + "': '" + key + "' must be a string, it is a " + type_name(*n));
}

template <typename T, typename Pred>
static std::vector<T> get_array(const toml::node* n, const std::string& key, const std::string& cfg, Pred ok,
                                const char* what) {
  const toml::array* a = n->as_array();
  if (!a) throw Error("config '" + cfg + "': '" + key + "' must be an array of " + what);
  std::vector<T> out;
  for (const auto& e : *a) {
    if (!ok(e)) throw Error("config '" + cfg + "': '" + key + "' must be an array of " + what);
    out.push_back(*e.value<T>());
  }
  return out;
}

template <>
std::vector<int64_t> Config::get<std::vector<int64_t>>(const std::string& key) const {
  MVAM_CONFIG_NODE(key);
  return get_array<int64_t>(n, key, name_, [](const toml::node& e) { return e.is_integer(); }, "integers");
}

template <>
std::vector<double> Config::get<std::vector<double>>(const std::string& key) const {
  MVAM_CONFIG_NODE(key);
  return get_array<double>(n, key, name_, [](const toml::node& e) { return e.is_number(); }, "numbers");
}

template <>
std::vector<std::string> Config::get<std::vector<std::string>>(const std::string& key) const {
  MVAM_CONFIG_NODE(key);
  return get_array<std::string>(n, key, name_, [](const toml::node& e) { return e.is_string(); }, "strings");
}

std::string Config::to_toml() const {
  std::ostringstream s;
  s << "# resolved memoryvam config (preset: " << name_ << ")\n" << impl_->table << "\n";
  return s.str();
}

void Config::write(const std::string& path) const { write_file_atomic(path, to_toml()); }

}  // namespace mvam::core
