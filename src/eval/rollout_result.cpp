#include "memoryvam/eval/rollout_result.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/eval/table.h"

namespace mvam::eval {

using nlohmann::ordered_json;

namespace {

ordered_json to_j(const metrics::EpisodeResult& e) {
  ordered_json j;
  j["task"] = e.task;
  j["seed"] = e.seed;
  j["variant"] = e.variant;
  j["backbone"] = e.backbone;
  j["success"] = e.success;
  j["subgoals_done"] = e.subgoals_done;
  j["subgoals_total"] = e.subgoals_total;
  j["steps"] = e.steps;
  j["end_reason"] = to_string(e.end_reason);
  j["env_reason"] = e.env_reason;
  j["completion_step"] = e.completion_step;
  j["gate_trace"] = e.gate_trace;
  if (!e.task_facts.empty()) j["task_facts"] = e.task_facts;
  return j;
}

metrics::EpisodeResult from_j(const nlohmann::json& j, const std::string& where) {
  try {
    metrics::EpisodeResult e;
    e.task = j.at("task").get<std::string>();
    e.seed = j.at("seed").get<int64_t>();
    e.variant = j.at("variant").get<std::string>();
    e.backbone = j.at("backbone").get<std::string>();
    e.success = j.at("success").get<bool>();
    e.subgoals_done = j.at("subgoals_done").get<int64_t>();
    e.subgoals_total = j.at("subgoals_total").get<int64_t>();
    e.steps = j.at("steps").get<int64_t>();
    e.end_reason = metrics::parse_end_reason(j.at("end_reason").get<std::string>());
    e.env_reason = j.value("env_reason", std::string());  // absent in files written before it existed
    e.completion_step = j.value("completion_step", int64_t{-1});
    if (j.contains("gate_trace")) e.gate_trace = j.at("gate_trace").get<std::vector<double>>();
    if (j.contains("task_facts")) e.task_facts = j.at("task_facts").get<std::map<std::string, int64_t>>();
    e.validate();
    return e;
  } catch (const nlohmann::json::exception& ex) {
    throw Error(where + ": bad episode record (" + ex.what() + ")");
  } catch (const Error& ex) {
    throw Error(where + ": " + ex.what());
  }
}

const std::vector<std::string> kCsvColumns{"task",         "seed",  "variant",    "backbone",        "success",
                                           "subgoals_done", "subgoals_total", "tiered_success", "steps",
                                           "end_reason",    "env_reason",     "completion_step", "gate_trace"};

std::string fmt_double(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

int64_t to_i64(const std::string& s, const std::string& where) {
  try {
    size_t used = 0;
    const long long v = std::stoll(s, &used);
    if (used != s.size()) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw Error(where + ": '" + s + "' is not an integer");
  }
}

}  // namespace

std::string episode_to_json(const metrics::EpisodeResult& episode) { return to_j(episode).dump(); }

metrics::EpisodeResult episode_from_json(const std::string& text, const std::string& origin) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& ex) {
    throw Error(origin + ": not JSON (" + ex.what() + ")");
  }
  return from_j(j, origin);
}

void write_episodes_json(const std::string& path, const std::vector<metrics::EpisodeResult>& episodes) {
  ordered_json arr = ordered_json::array();
  for (const auto& e : episodes) {
    e.validate();
    arr.push_back(to_j(e));
  }
  core::write_file_atomic(path, arr.dump(1) + "\n");
}

void append_episode_jsonl(const std::string& path, const metrics::EpisodeResult& episode) {
  episode.validate();
  std::ofstream out(path, std::ios::app);
  if (!out) throw Error(path + ": cannot open for appending");
  out << to_j(episode).dump() << '\n';
  out.flush();
  if (!out) throw Error(path + ": write failed (disk full?)");
}

void write_episodes_csv(const std::string& path, const std::vector<metrics::EpisodeResult>& episodes) {
  std::ostringstream out;
  for (size_t i = 0; i < kCsvColumns.size(); ++i) out << (i ? "," : "") << kCsvColumns[i];
  out << '\n';
  for (const auto& e : episodes) {
    e.validate();
    std::string trace;
    for (size_t i = 0; i < e.gate_trace.size(); ++i) trace += (i ? " " : "") + fmt_double(e.gate_trace[i]);
    out << csv_escape(e.task) << ',' << e.seed << ',' << csv_escape(e.variant) << ',' << csv_escape(e.backbone)
        << ',' << (e.success ? 1 : 0) << ',' << e.subgoals_done << ',' << e.subgoals_total << ','
        << fmt_double(e.tiered_success()) << ',' << e.steps << ',' << to_string(e.end_reason) << ','
        << csv_escape(e.env_reason) << ',' << e.completion_step << ',' << trace << '\n';
  }
  core::write_file_atomic(path, out.str());
}

std::vector<metrics::EpisodeResult> read_episodes(const std::string& path) {
  const std::string ext = std::filesystem::path(path).extension().string();
  std::vector<metrics::EpisodeResult> out;
  if (ext == ".json") {
    nlohmann::json arr;
    try {
      arr = nlohmann::json::parse(core::read_file(path));
    } catch (const nlohmann::json::exception& ex) {
      throw Error(path + ": not JSON (" + ex.what() + ")");
    }
    if (!arr.is_array()) throw Error(path + ": expected a JSON array of episodes");
    for (size_t i = 0; i < arr.size(); ++i) out.push_back(from_j(arr[i], path + " record " + std::to_string(i)));
    return out;
  }
  std::istringstream in(core::read_file(path));
  std::string line;
  int64_t line_no = 0;
  if (ext == ".jsonl") {
    while (std::getline(in, line)) {
      ++line_no;
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      out.push_back(episode_from_json(line, path + " line " + std::to_string(line_no)));
    }
    return out;
  }
  if (ext == ".csv") {
    if (!std::getline(in, line)) throw Error(path + ": empty CSV, expected a header row");
    ++line_no;
    // Files written before env_reason existed have every column but that one; they read with it empty.
    const auto env_column = std::find(kCsvColumns.begin(), kCsvColumns.end(), "env_reason") - kCsvColumns.begin();
    std::vector<std::string> before_env_reason = kCsvColumns;
    before_env_reason.erase(before_env_reason.begin() + env_column);
    const auto header = parse_csv_line(line);
    const bool without_env_reason = header == before_env_reason;
    if (header != kCsvColumns && !without_env_reason)
      throw Error(path + ": CSV header does not match the episode columns");
    while (std::getline(in, line)) {
      ++line_no;
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      const std::string where = path + " line " + std::to_string(line_no);
      auto f = parse_csv_line(line);
      if (without_env_reason && f.size() == before_env_reason.size()) f.insert(f.begin() + env_column, "");
      if (f.size() != kCsvColumns.size())
        throw Error(where + ": " + std::to_string(f.size()) + " fields, expected " +
                    std::to_string(kCsvColumns.size()));
      metrics::EpisodeResult e;
      e.task = f[0];
      e.seed = to_i64(f[1], where);
      e.variant = f[2];
      e.backbone = f[3];
      e.success = to_i64(f[4], where) != 0;
      e.subgoals_done = to_i64(f[5], where);
      e.subgoals_total = to_i64(f[6], where);
      e.steps = to_i64(f[8], where);
      try {
        e.end_reason = metrics::parse_end_reason(f[9]);
      } catch (const Error& ex) {
        throw Error(where + ": " + ex.what());
      }
      e.env_reason = f[env_column];
      e.completion_step = to_i64(f[11], where);
      std::istringstream ts(f[12]);
      std::string tok;
      while (ts >> tok) {
        try {
          e.gate_trace.push_back(std::stod(tok));
        } catch (const std::exception&) {
          throw Error(where + ": gate_trace entry '" + tok + "' is not a number");
        }
      }
      try {
        e.validate();
      } catch (const Error& ex) {
        throw Error(where + ": " + ex.what());
      }
      out.push_back(std::move(e));
    }
    return out;
  }
  throw Error(path + ": unknown episode file extension '" + ext + "'; use .json, .jsonl or .csv");
}

}  // namespace mvam::eval
