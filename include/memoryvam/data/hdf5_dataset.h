#pragma once
// Demonstration datasets in the LIBERO / LIBERO-Mem HDF5 layout (robomimic's layout, which LIBERO extends):
//
//   data/                         attrs: total, num_demos, env_name, env_args (JSON), problem_info (JSON), ...
//   data/demo_N/actions           [T, 7]
//   data/demo_N/obs/agentview_rgb [T, H, W, 3] uint8, upright
//   data/demo_N/obs/eye_in_hand_rgb, obs/ee_pos [T,3], obs/ee_ori [T,3], obs/gripper_states [T,2],
//   data/demo_N/obs/joint_states [T, J], rewards [T], dones [T]
//   data/demo_N/subgoal_progress [T] int32 (memoryvam); attrs: num_samples, task, instruction, seed, success
//
// Every dataset is chunked with a Fletcher-32 checksum and files use the HDF5 1.10 format (checksummed metadata
// and chunk indices), so damaged bytes become read errors instead of wrong values; reading them needs HDF5 >= 1.10.
// Writing goes to a temporary name that close() renames into place. Reading accepts files written here and
// files from LIBERO / LIBERO-Mem: keys it does not use (states, robot_states, ee_states, bddl_file_content, ...)
// are ignored, numeric datasets of any width are converted, and a missing key it needs is a one-line
// mvam::Error naming the file and the key. A truncated or corrupt file is an mvam::Error, never a crash;
// HDF5's own error-stack printing is silenced.
//
//   mvam::data::DatasetWriter w("bowl_x3.hdf5");
//   w.write(episode);  ...  w.close();
//   mvam::data::DatasetReader r("bowl_x3.hdf5");
//   for (int64_t i = 0; i < r.size(); ++i) mvam::data::Episode ep = r.read(i);
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "memoryvam/data/episode.h"

namespace mvam::data {

/// The HDF5 library version this process runs, e.g. "1.10.8".
std::string hdf5_version();

struct DatasetWriterOptions {
  /// gzip level 0-9 for the image datasets (chunked one frame per chunk); 0 stores them uncompressed.
  int image_compression = 4;
  /// Stored as the `data` group's env_args attribute (JSON); "" writes a small default naming the task.
  std::string env_args_json;
};

/// Writes episodes as data/demo_0, data/demo_1, ... into `path` (through `path`.tmp.<pid>).
class DatasetWriter {
 public:
  explicit DatasetWriter(std::string path, DatasetWriterOptions options = {});
  ~DatasetWriter();  ///< without close(), removes the temporary file
  DatasetWriter(const DatasetWriter&) = delete;
  DatasetWriter& operator=(const DatasetWriter&) = delete;

  /// Validates and appends one episode as the next demo_N.
  void write(const Episode& episode);
  /// Writes the `data` group's summary attributes, closes the file and renames it into place.
  void close();
  int64_t num_demos() const { return num_demos_; }
  const std::string& path() const { return path_; }

 private:
  struct Handles;
  std::string path_, temp_;
  DatasetWriterOptions options_;
  std::unique_ptr<Handles> h_;
  int64_t num_demos_ = 0, total_samples_ = 0;
  std::string first_task_, first_instruction_;
  bool closed_ = false;
};

/// What a reader needs to know about one file before loading episodes.
struct DatasetInfo {
  std::vector<std::string> demos;  ///< group names under data/, in numeric order (demo_0, demo_1, ..., demo_10)
  std::string env_args_json;       ///< the data group's env_args attribute ("" when absent)
  std::string problem_info_json;   ///< the data group's problem_info attribute ("" when absent)
  std::string default_task;        ///< task name from attributes, else the file name's stem
  std::string default_instruction; ///< problem_info's language_instruction ("" when absent)
};

struct ReadOptions {
  bool images = true;  ///< false leaves agentview_rgb / eye_in_hand_rgb undefined (metadata and low-dim only)
};

/// Opens a dataset file and reads episodes from it on demand.
class DatasetReader {
 public:
  explicit DatasetReader(std::string path);
  ~DatasetReader();
  DatasetReader(const DatasetReader&) = delete;
  DatasetReader& operator=(const DatasetReader&) = delete;

  int64_t size() const { return static_cast<int64_t>(info_.demos.size()); }
  const DatasetInfo& info() const { return info_; }
  /// Reads the i-th demo (in info().demos order).
  Episode read(int64_t index, const ReadOptions& options = {}) const;
  /// Reads a demo by its group name, e.g. "demo_3".
  Episode read(const std::string& demo, const ReadOptions& options = {}) const;

 private:
  struct Handles;
  std::string path_;
  std::unique_ptr<Handles> h_;
  DatasetInfo info_;
};

/// Writes every episode to `path` in one go.
void write_dataset(const std::string& path, const std::vector<Episode>& episodes,
                   const DatasetWriterOptions& options = {});
/// Reads every episode of `path`.
std::vector<Episode> read_dataset(const std::string& path, const ReadOptions& options = {});

}  // namespace mvam::data
