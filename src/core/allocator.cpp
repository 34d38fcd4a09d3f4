#include "memoryvam/core/allocator.h"

#include <malloc.h>
#include <sys/resource.h>

#include <cstdlib>
#include <mutex>

namespace mvam::core {

namespace {

constexpr int64_t kMmapThreshold = int64_t{32} << 20;   // glibc refuses more (HEAP_MAX_SIZE / 2)
constexpr int64_t kTrimThreshold = int64_t{256} << 20;

AllocatorSettings& settings() {
  static AllocatorSettings s;
  return s;
}

}  // namespace

std::string AllocatorSettings::describe() const {
  if (!configured) return "glibc defaults (adaptive mmap/trim thresholds)";
  return "mmap threshold " + std::to_string(mmap_threshold >> 20) + " MiB, trim threshold " +
         std::to_string(trim_threshold >> 20) + " MiB (freed tensor memory stays in the process)";
}

AllocatorSettings configure_allocator() {
  static std::once_flag once;
  std::call_once(once, [] {
    const char* opt_out = std::getenv("MVAM_DEFAULT_MALLOC");
    if (opt_out && *opt_out && std::string(opt_out) != "0") return;
    // Setting either threshold explicitly also turns off glibc's adaptive adjustment of both.
    if (mallopt(M_MMAP_THRESHOLD, static_cast<int>(kMmapThreshold)) != 1) return;
    if (mallopt(M_TRIM_THRESHOLD, static_cast<int>(kTrimThreshold)) != 1) return;
    settings() = {true, kMmapThreshold, kTrimThreshold};
  });
  return settings();
}

AllocatorSettings allocator_settings() { return settings(); }

int64_t minor_page_faults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

}  // namespace mvam::core
