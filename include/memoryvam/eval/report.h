#pragma once
// The report folder of a reproduce/demo run, and the report.md assembled from it (JSON in, Markdown out).
//
// Folder layout (everything optional except the folder itself):
//   <dir>/report_meta.json   {"title": ..., "command": ..., "machine": ..., "notes": [...]}
//   <dir>/phases.json        [{"name": "collect", "wall_s": 312.5, "status": "done", "note": "...", "lane": "lane1", "pid": 123}, ...]
//   <dir>/tables/<stem>.json  Table JSON written by write_table (the .md/.csv beside it are linked)
//   <dir>/plots/<name>.png    linked as images
//   <dir>/configs/<name>.toml resolved configs, linked and inlined
//
//   mvam::eval::record_phase(dir, {"stage1_full_unet", 1234.5, "done"});   // upserts by name, atomic, locked
//   mvam::eval::write_report(dir);                                         // <dir>/report.md, atomic
//
// Sections follow that order; tables, plots and configs are sorted by file name (prefix them "01_", "02_" to order).
#include <cstdint>
#include <string>
#include <vector>

namespace mvam::eval {

struct PhaseTiming {
  std::string name;
  double wall_s = 0.0;
  /// "done", "running", "skipped" (resumed from an earlier run), "failed", "interrupted" (SIGINT / SIGTERM), ...
  std::string status = "done";
  std::string note;
  /// The lane (a process running beside others, eval/pipeline.h) that ran it; empty for a phase that ran alone.
  std::string lane;
  /// The process that recorded it (0: unknown): a "running" phase whose process is gone is free to claim again.
  int64_t pid = 0;
};

/// A phase a lane may run once the phases it reads from are done.
struct PhaseCandidate {
  std::string name;
  std::vector<std::string> after;
};

/// What claim_phase found.
struct PhaseClaim {
  std::string name;      ///< the phase now recorded as running by the caller ("" when none was free)
  bool waiting = false;  ///< none was free, but one may be once a phase running elsewhere is done
};

/// Reads <dir>/phases.json (empty when the file does not exist).
std::vector<PhaseTiming> read_phases(const std::string& dir);
/// Replaces the phase with the same name, or appends it; rewrites phases.json atomically, holding an exclusive lock
/// on <dir>/phases.json.lock so that processes recording phases side by side lose no update.
void record_phase(const std::string& dir, const PhaseTiming& phase);
/// Under the same lock: the first of `candidates` (in order) that is not done, not running in a live process, not
/// failed, and whose `after` phases are all done; recorded as running by `lane` and this process. A phase that
/// failed blocks the candidates after it, which are then neither free nor waited for.
PhaseClaim claim_phase(const std::string& dir, const std::vector<PhaseCandidate>& candidates, const std::string& lane);
/// Makes every "running" and "failed" record "interrupted", so that this invocation's lanes may claim them again
/// (called once before the lanes start: no process of an earlier invocation is running).
void release_phases(const std::string& dir);

/// The Markdown text of the report for `dir`. Throws mvam::Error when the folder does not exist or a JSON file in it
/// is malformed (naming the file).
std::string render_report(const std::string& dir);
/// Writes render_report(dir) to <dir>/report.md atomically and returns that path.
std::string write_report(const std::string& dir);

/// "1 h 02 min", "3 min 05 s", "12.3 s".
std::string format_duration(double seconds);

}  // namespace mvam::eval
