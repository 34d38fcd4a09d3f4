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
// Pauses (pause_rate > 0) vary a demonstration's rhythm: before any expert step a pause may start, and for its
// 1..pause_max steps the gripper holds still (zero motion, the grip as last executed). A paused step's recorded
// action is the expert's command for that state (the one executed when the pause ends), not the zero motion: the
// pause perturbs time and the label stays the expert's, so a policy does not learn to pause (a first version that
// recorded the zero motion made the policy pause and run out of time: docs/results.md). Replaying a paused file's
// actions therefore does not reproduce its frames. Without pauses every demonstration of a task has the same
// rhythm, so elapsed time alone tells how far it has come, and a memory trained on them learns the clock.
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
  double pause_rate = 0.0;  ///< probability that a pause starts before an expert step, in [0, 1)
  int pause_max = 20;       ///< a pause lasts 1..pause_max steps (uniform)
};

struct CollectSummary {
  int64_t written = 0, attempts = 0, successes = 0, steps = 0;
  double seconds = 0.0, megabytes = 0.0;
  double expert_success_rate() const { return attempts ? double(successes) / double(attempts) : 0.0; }
};

/// Collects into `out_path` (written under a temporary name, renamed when complete), then re-reads the last
/// episode and checks it equals what was written. Pauses are drawn from the episode's seed, so a file is the same
/// on every run. Throws mvam::Error for an unknown task, for pause options out of range, when the expert fails
/// so often that 2·episodes + 10 attempts do not yield enough successes, or when the read-back check fails.
CollectSummary collect_demonstrations(const std::string& task, const std::string& out_path, const CollectOptions& options);

}  // namespace mvam::collect
