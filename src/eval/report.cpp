#include "memoryvam/eval/report.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/eval/table.h"

namespace mvam::eval {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

std::string format_duration(double s) {
  char buf[64];
  if (!std::isfinite(s) || s < 0) return "?";
  if (s < 60) {
    std::snprintf(buf, sizeof(buf), "%.1f s", s);
  } else if (s < 3600) {
    const long t = std::lround(s);
    std::snprintf(buf, sizeof(buf), "%ld min %02ld s", t / 60, t % 60);
  } else {
    const long m = std::lround(s / 60);
    std::snprintf(buf, sizeof(buf), "%ld h %02ld min", m / 60, m % 60);
  }
  return buf;
}

namespace {

nlohmann::json parse_json_file(const std::string& path) {
  try {
    return nlohmann::json::parse(core::read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": malformed JSON (" + std::string(e.what()) + ")");
  }
}

// An exclusive flock held for its lifetime: phases.json is read, changed and rewritten by each process of a lane.
class PhasesLock {
 public:
  explicit PhasesLock(const std::string& path) : fd_(::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644)) {
    if (fd_ < 0) throw Error(path + ": cannot open the phase record's lock file (is the report folder writable?)");
    while (::flock(fd_, LOCK_EX) != 0)
      if (errno != EINTR) {
        ::close(fd_);
        throw Error(path + ": cannot lock the phase record");
      }
  }
  ~PhasesLock() { ::close(fd_); }  // closing releases the lock
  PhasesLock(const PhasesLock&) = delete;
  PhasesLock& operator=(const PhasesLock&) = delete;

 private:
  int fd_;
};

// Files with one extension in a subfolder, sorted by name.
std::vector<fs::path> files_in(const fs::path& dir, const std::string& ext) {
  std::vector<fs::path> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file() && e.path().extension() == ext) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

std::vector<PhaseTiming> read_phases(const std::string& dir) {
  const std::string path = dir + "/phases.json";
  std::vector<PhaseTiming> out;
  if (!fs::exists(path)) return out;
  const auto j = parse_json_file(path);
  if (!j.is_array()) throw Error(path + ": expected a JSON array of phases");
  try {
    for (const auto& p : j) {
      PhaseTiming t;
      t.name = p.at("name").get<std::string>();
      t.wall_s = p.at("wall_s").get<double>();
      t.status = p.value("status", std::string("done"));
      t.note = p.value("note", std::string());
      t.lane = p.value("lane", std::string());
      t.pid = p.value("pid", int64_t{0});
      out.push_back(std::move(t));
    }
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": bad phase record (" + std::string(e.what()) + ")");
  }
  return out;
}

namespace {

void write_phases(const std::string& dir, const std::vector<PhaseTiming>& phases) {
  ordered_json arr = ordered_json::array();
  for (const auto& p : phases) {
    ordered_json j;
    j["name"] = p.name;
    j["wall_s"] = p.wall_s;
    j["status"] = p.status;
    if (!p.note.empty()) j["note"] = p.note;
    if (!p.lane.empty()) j["lane"] = p.lane;
    if (p.pid != 0) j["pid"] = p.pid;
    arr.push_back(j);
  }
  core::write_file_atomic(dir + "/phases.json", arr.dump(2) + "\n");
}

void upsert(std::vector<PhaseTiming>& phases, const PhaseTiming& phase) {
  auto it = std::find_if(phases.begin(), phases.end(), [&](const PhaseTiming& p) { return p.name == phase.name; });
  if (it == phases.end()) phases.push_back(phase);
  else *it = phase;
}

bool process_alive(int64_t pid) { return pid > 0 && (::kill(static_cast<pid_t>(pid), 0) == 0 || errno == EPERM); }

}  // namespace

void record_phase(const std::string& dir, const PhaseTiming& phase) {
  if (phase.name.empty()) throw Error("record_phase: empty phase name");
  const PhasesLock lock(dir + "/phases.json.lock");
  auto phases = read_phases(dir);
  upsert(phases, phase);
  write_phases(dir, phases);
}

PhaseClaim claim_phase(const std::string& dir, const std::vector<PhaseCandidate>& candidates, const std::string& lane) {
  const PhasesLock lock(dir + "/phases.json.lock");
  auto phases = read_phases(dir);
  // Each phase's status; a running phase whose process is gone was cut short: free again.
  std::map<std::string, std::string> by_name;
  for (const auto& p : phases)
    by_name[p.name] = p.status == "running" && !process_alive(p.pid) ? std::string("interrupted") : p.status;
  const auto status = [&](const std::string& n) {
    const auto it = by_name.find(n);
    return it == by_name.end() ? std::string() : it->second;
  };
  // Blocked: failed in this invocation, or after a blocked phase (candidates come after what they read from).
  std::map<std::string, bool> blocked;
  PhaseClaim claim;
  for (const auto& c : candidates) {
    const std::string s = status(c.name);
    bool b = s == "failed";
    bool ready = true;
    for (const auto& a : c.after) {
      b = b || blocked[a];
      ready = ready && status(a) == "done";
    }
    blocked[c.name] = b;
    if (s == "done" || b) continue;
    if (s == "running" || !ready) {
      claim.waiting = true;
      continue;
    }
    claim.name = c.name;
    claim.waiting = false;
    upsert(phases, {c.name, 0.0, "running", "", lane, static_cast<int64_t>(::getpid())});
    write_phases(dir, phases);
    return claim;
  }
  return claim;
}

void release_phases(const std::string& dir) {
  const PhasesLock lock(dir + "/phases.json.lock");
  auto phases = read_phases(dir);
  for (auto& p : phases)
    if (p.status == "running" || p.status == "failed") p.status = "interrupted";
  write_phases(dir, phases);
}

std::string render_report(const std::string& dir) {
  if (!fs::is_directory(dir)) throw Error(dir + ": report folder does not exist");
  std::string md;

  // Title, command, machine and free notes.
  std::string title = "memoryvam report";
  nlohmann::json meta;
  if (fs::exists(dir + "/report_meta.json")) {
    meta = parse_json_file(dir + "/report_meta.json");
    if (!meta.is_object()) throw Error(dir + "/report_meta.json: expected a JSON object");
    title = meta.value("title", title);
  }
  md += "# " + title + "\n\n";
  if (meta.is_object()) {
    if (meta.contains("command")) md += "Command: `" + meta["command"].get<std::string>() + "`  \n";
    if (meta.contains("machine")) md += "Machine: " + meta["machine"].get<std::string>() + "  \n";
    if (meta.contains("notes"))
      for (const auto& n : meta["notes"]) md += n.get<std::string>() + "  \n";
    md += "\n";
  }

  // Wall time of every phase, with the total.
  const auto phases = read_phases(dir);
  if (!phases.empty()) {
    Table t;
    t.title = "Wall time by phase";
    // A lane column only when lanes ran (phases of one lane ran one after another, beside the other lanes').
    const bool any_lane = std::any_of(phases.begin(), phases.end(), [](const PhaseTiming& p) { return !p.lane.empty(); });
    auto row = [&](const std::string& name, const std::string& lane, const std::string& status, double s,
                   const std::string& note) {
      std::vector<Cell> r = {Cell::text(name), Cell::text(status), Cell::text(format_duration(s)), Cell::number(s, 1),
                             Cell::text(note)};
      if (any_lane) r.insert(r.begin() + 1, Cell::text(lane));
      t.rows.push_back(std::move(r));
    };
    t.columns = {"phase", "status", "wall time", "seconds", "note"};
    if (any_lane) t.columns.insert(t.columns.begin() + 1, "lane");
    double total = 0, alone = 0;
    std::map<std::string, double> lanes;
    for (const auto& p : phases) {
      row(p.name, p.lane, p.status, p.wall_s, p.note);
      total += p.wall_s;
      (p.lane.empty() ? alone : lanes[p.lane]) += p.wall_s;
    }
    row("**total**", "", "", total, "");
    if (any_lane) {
      double longest = 0;
      for (const auto& [lane, s] : lanes) longest = std::max(longest, s);
      row("**wall time at least, lanes side by side**", "", "", alone + longest,
          "the phases outside lanes + the busiest lane (a lane's waits for another's phases are not counted)");
    }
    md += "## Phases\n\n" + to_markdown(t) + "\n";
  }

  // Result tables, each with links to its CSV and JSON.
  const auto tables = files_in(fs::path(dir) / "tables", ".json");
  if (!tables.empty()) {
    md += "## Tables\n\n";
    for (const auto& p : tables) {
      const Table t = read_table_json(p.string());
      md += to_markdown(t);
      const std::string stem = "tables/" + p.stem().string();
      md += "\n[" + p.stem().string() + ".csv](" + stem + ".csv) · [" + p.stem().string() + ".json](" + stem +
            ".json)\n\n";
    }
  }

  // Plots as inline images.
  const auto plots = files_in(fs::path(dir) / "plots", ".png");
  if (!plots.empty()) {
    md += "## Plots\n\n";
    for (const auto& p : plots) md += "![" + p.stem().string() + "](plots/" + p.filename().string() + ")\n\n";
  }

  // Resolved configs, linked and inlined so the report stands alone.
  const auto configs = files_in(fs::path(dir) / "configs", ".toml");
  if (!configs.empty()) {
    md += "## Resolved configs\n\n";
    for (const auto& p : configs) {
      md += "<details><summary>" + p.filename().string() + "</summary>\n\n[configs/" + p.filename().string() +
            "](configs/" + p.filename().string() + ")\n\n```toml\n" + core::read_file(p.string());
      if (md.back() != '\n') md += "\n";
      md += "```\n\n</details>\n\n";
    }
  }
  return md;
}

std::string write_report(const std::string& dir) {
  const std::string path = dir + "/report.md";
  core::write_file_atomic(path, render_report(dir));
  return path;
}

}  // namespace mvam::eval
