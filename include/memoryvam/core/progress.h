#pragma once
// Progress for long loops (collection, training, evaluation): a redrawn bar on a terminal, a periodic line
// otherwise (CI logs), both with count, rate and ETA. MVAM_PROGRESS=0 silences it.
//
//   mvam::core::Progress bar("collect bowl_x3", 50, "ep");
//   for (...) { ...; bar.update(1, "success 49/50"); }
//   bar.finish();
#include <chrono>
#include <cstdint>
#include <string>

namespace mvam::core {

class Progress {
 public:
  Progress(std::string label, int64_t total, std::string unit = "it");
  ~Progress();
  /// Advances by n and redraws (at most ~10 times a second on a terminal, every 10 s otherwise).
  void update(int64_t n = 1, const std::string& postfix = "");
  /// Prints the final line once.
  void finish();
  int64_t count() const { return count_; }
  double rate() const;  ///< units per second so far
  double eta_seconds() const;
  /// The line that would be printed now (tested; also used for non-terminal output).
  std::string line() const;

 private:
  void draw(bool final);
  std::string label_, unit_, postfix_;
  int64_t total_, count_ = 0;
  std::chrono::steady_clock::time_point start_, last_draw_;
  bool tty_, enabled_, finished_ = false;
};

/// Formats seconds as "1h02m", "3m05s" or "12s".
std::string format_duration(double seconds);

}  // namespace mvam::core
