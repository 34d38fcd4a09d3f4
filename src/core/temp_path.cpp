#include "memoryvam/core/temp_path.h"

#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>

#include <spdlog/spdlog.h>

namespace mvam::core {

namespace fs = std::filesystem;

std::string temp_path(const std::string& path) { return path + ".tmp." + std::to_string(::getpid()); }

int remove_stale_temporaries(const std::string& folder) {
  std::error_code ec;
  const fs::path dir = folder.empty() ? fs::path(".") : fs::path(folder);
  if (!fs::is_directory(dir, ec)) return 0;
  int removed = 0;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    const size_t at = name.rfind(".tmp.");
    if (at == std::string::npos || at + 5 >= name.size()) continue;
    const std::string digits = name.substr(at + 5);
    if (digits.find_first_not_of("0123456789") != std::string::npos || digits.size() > 9) continue;
    const pid_t pid = static_cast<pid_t>(std::stol(digits));
    // kill(pid, 0) fails with ESRCH only when no such process exists.
    if (pid <= 0 || pid == ::getpid() || ::kill(pid, 0) == 0 || errno != ESRCH) continue;
    if (fs::remove(entry.path(), ec)) {
      ++removed;
      spdlog::info("removed {} left by a killed process ({})", entry.path().string(), pid);
    }
  }
  return removed;
}

}  // namespace mvam::core
