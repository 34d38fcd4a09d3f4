#include "memoryvam/core/progress.h"

#include "memoryvam/core/interrupt.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>

#include <fmt/format.h>

namespace mvam::core {

using Clock = std::chrono::steady_clock;

std::string format_duration(double s) {
  if (!(s >= 0) || s > 1e7) return "--";
  const auto t = static_cast<int64_t>(s + 0.5);
  if (t >= 3600) return fmt::format("{}h{:02d}m", t / 3600, (t % 3600) / 60);
  if (t >= 60) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  return fmt::format("{}s", t);
}

Progress::Progress(std::string label, int64_t total, std::string unit)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total), start_(Clock::now()), last_draw_(start_) {
  tty_ = ::isatty(STDERR_FILENO);
  const char* env = std::getenv("MVAM_PROGRESS");
  enabled_ = !(env && std::strcmp(env, "0") == 0);
}

Progress::~Progress() { finish(); }

double Progress::rate() const {
  const double dt = std::chrono::duration<double>(Clock::now() - start_).count();
  return dt > 0 ? count_ / dt : 0.0;
}

double Progress::eta_seconds() const {
  const double r = rate();
  return (r > 0 && total_ > 0) ? (total_ - count_) / r : -1.0;
}

std::string Progress::line() const {
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  std::string bar;
  if (total_ > 0) {
    const int width = 24;
    const int filled = static_cast<int>(width * std::min<int64_t>(count_, total_) / total_);
    bar = "[" + std::string(filled, '#') + std::string(width - filled, '.') + "] ";
  }
  const double r = rate();
  const std::string rate_s = r >= 1 || r == 0 ? fmt::format("{:.1f} {}/s", r, unit_)
                                              : fmt::format("{:.1f} s/{}", 1.0 / r, unit_);
  std::string s = fmt::format("{} {}{}/{} {} elapsed {} ETA {}", label_, bar, count_, total_, rate_s,
                              format_duration(elapsed), format_duration(eta_seconds()));
  if (!postfix_.empty()) s += "  " + postfix_;
  return s;
}

void Progress::update(int64_t n, const std::string& postfix) {
  check_stop();  // every loop that shows progress stops within one unit of SIGINT / SIGTERM (interrupt.h)
  count_ += n;
  if (!postfix.empty()) postfix_ = postfix;
  const auto now = Clock::now();
  const double since = std::chrono::duration<double>(now - last_draw_).count();
  if ((tty_ && since >= 0.1) || (!tty_ && since >= 10.0)) {
    last_draw_ = now;
    draw(false);
  }
}

void Progress::finish() {
  if (finished_) return;
  finished_ = true;
  draw(true);
}

void Progress::draw(bool final) {
  if (!enabled_) return;
  const std::string s = line();
  if (tty_)
    std::fprintf(stderr, "\r\033[K%s%s", s.c_str(), final ? "\n" : "");
  else
    std::fprintf(stderr, "%s\n", s.c_str());
  std::fflush(stderr);
}

}  // namespace mvam::core
