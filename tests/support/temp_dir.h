#pragma once
// A fresh folder under the system temp dir, removed when the object dies. Free of libtorch, so the sim tests
// (built without the precompiled header) can use it too.
#include <filesystem>
#include <random>
#include <string>

namespace mvam::test {

class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() / ("mvam_test_" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string path() const { return path_.string(); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

}  // namespace mvam::test
