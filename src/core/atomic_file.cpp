#include "memoryvam/core/atomic_file.h"

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "memoryvam/core/error.h"
#include "memoryvam/core/regular_file.h"
#include "memoryvam/core/temp_path.h"

namespace mvam::core {

namespace fs = std::filesystem;

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)) {
  fs::path p(path_);
  if (p.has_parent_path() && !fs::exists(p.parent_path()))
    throw Error(path_ + ": folder " + p.parent_path().string() + " does not exist; create it first");
  remove_stale_temporaries(p.parent_path().string());
  temp_ = core::temp_path(path_);
  out_.open(temp_, std::ios::binary | std::ios::trunc);
  if (!out_) throw Error(path_ + ": cannot open " + temp_ + " for writing (permissions? disk full?)");
}

AtomicFile::~AtomicFile() {
  if (!committed_) {
    out_.close();
    std::remove(temp_.c_str());
  }
}

void AtomicFile::commit() {
  out_.flush();
  if (!out_) throw Error(path_ + ": write failed (disk full?)");
  out_.close();
  std::error_code ec;
  fs::rename(temp_, path_, ec);
  if (ec) throw Error(path_ + ": cannot rename " + temp_ + " into place: " + ec.message());
  committed_ = true;
}

void write_file_atomic(const std::string& path, const std::string& bytes) {
  AtomicFile f(path);
  f.stream().write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  f.commit();
}

std::string read_file(const std::string& path) {
  require_regular_file(path);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open (does the file exist?)");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void make_dirs(const std::string& path) {
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec) throw Error(path + ": cannot create folder: " + ec.message());
}

}  // namespace mvam::core
