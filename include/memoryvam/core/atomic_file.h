#pragma once
// Write-then-rename, so a crash or a bad input never leaves a half-written output under the final name.
#include <fstream>
#include <string>

namespace mvam::core {

/// A file written under a temporary name in the target's folder; commit() renames it into place.
/// Destroying an uncommitted AtomicFile deletes the temporary.
class AtomicFile {
 public:
  explicit AtomicFile(std::string path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  std::ofstream& stream() { return out_; }
  const std::string& temp_path() const { return temp_; }
  /// Flushes, closes and renames. Throws mvam::Error when any step fails.
  void commit();

 private:
  std::string path_, temp_;
  std::ofstream out_;
  bool committed_ = false;
};

/// Writes `bytes` to `path` atomically.
void write_file_atomic(const std::string& path, const std::string& bytes);

/// Reads a whole file; throws mvam::Error naming the path when it cannot be opened.
std::string read_file(const std::string& path);

/// Creates a folder and its parents; throws mvam::Error on failure.
void make_dirs(const std::string& path);

}  // namespace mvam::core
