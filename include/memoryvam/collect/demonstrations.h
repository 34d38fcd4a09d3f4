#pragma once
// Demonstration collection: a task's scripted expert in the simulator, written as a LIBERO-layout HDF5 file
// (data/hdf5_dataset.h). It is an area of its own over sim and data, so `memoryvam collect` and the pipeline
// (eval/pipeline.h) share it without linking the policy or the trainers.
//
//   mvam::collect::CollectOptions o;  o.episodes = 50;  o.resolution = 64;
//   auto s = mvam::collect::collect_demonstrations("bowl_x3", "data/bowl_x3.hdf5", o);
//   // s.written == 50, s.successes / s.attempts = the expert's success rate
//
// Failed expert episodes are dropped by default (a demonstration set shows successes, like LIBERO's human demos)
// and collection continues with further seeds until `episodes` successes are written; keep_failed writes them too
// (attribute success = 0). Episode seeds are derived from (seed, task, attempt) with the top bit set
// (kCollectionSeedBit); evaluation seeds are seed_base + i below 2^62, so the two sets are disjoint by construction.
//
// Varied speeds (speed_min < 1) vary a demonstration's rhythm: each stretch between two changes of the grip command
// moves at a speed drawn from [speed_min, 1] (collect/varied_speed_expert.h). Without them every demonstration of a
// task has the same rhythm, so elapsed time alone tells how far it has come, and a memory trained on them learns the
// clock (docs/results.md, "Demonstrations at varied rhythms", which also measures random pauses: they made the policy
// stall).
#include <cstdint>
#include <string>

namespace mvam::collect {

/// Set in every collection seed and never in an evaluation seed (EvalOptions::validate keeps those below 2^62).
inline constexpr uint64_t kCollectionSeedBit = uint64_t{1} << 63;

struct CollectOptions {
  int64_t episodes = 50;  ///< episodes to write
  uint64_t seed = 0;      ///< base seed
  int resolution = 128;   ///< square camera resolution
  int compression = 4;    ///< gzip level 0-9 for the images
  bool keep_failed = false;
  double speed_min = 1.0;  ///< each stretch between grip changes moves at a speed in [speed_min, 1]; 1 = full speed
};

struct CollectSummary {
  int64_t written = 0, attempts = 0, successes = 0, steps = 0;
  double seconds = 0.0, megabytes = 0.0;
  double expert_success_rate() const { return attempts ? double(successes) / double(attempts) : 0.0; }
};

/// Collects into `out_path` (written under a temporary name, renamed when complete), then re-reads the last
/// episode and checks it equals what was written. Speeds are drawn from the episode's seed, so a file is the same
/// on every run. Throws mvam::Error for an unknown task, for speed_min outside (0, 1], when the expert fails
/// so often that 2·episodes + 10 attempts do not yield enough successes, or when the read-back check fails.
CollectSummary collect_demonstrations(const std::string& task, const std::string& out_path, const CollectOptions& options);

}  // namespace mvam::collect
