#pragma once
// Metrics a user can plot: one JSON object per line (metrics.jsonl), flushed after every record so a killed
// run keeps everything up to its last step. Resuming appends to the same file.
#include <cstdint>
#include <fstream>
#include <map>
#include <string>

namespace mvam::core {

class MetricsWriter {
 public:
  /// Opens `path` for appending (creates it).
  explicit MetricsWriter(const std::string& path);
  /// Writes {"step": step, <name>: <value>...}.
  void log(int64_t step, const std::map<std::string, double>& values);

 private:
  std::string path_;
  std::ofstream out_;
};

}  // namespace mvam::core
