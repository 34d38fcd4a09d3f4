#include "memoryvam/core/regular_file.h"

#include <filesystem>

#include "memoryvam/core/error.h"

namespace mvam::core {

namespace fs = std::filesystem;

void require_regular_file(const std::string& path) {
  std::error_code ec;
  const auto st = fs::status(path, ec);
  if (!fs::exists(st)) throw Error(path + ": no such file");
  if (!fs::is_regular_file(st))
    throw Error(path + ": not a regular file (" +
                (fs::is_directory(st) ? std::string("a folder") : std::string("a device, FIFO or socket")) +
                "); give the path of a file");
}

}  // namespace mvam::core
