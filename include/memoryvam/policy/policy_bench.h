#pragma once
// Latency of the closed-loop policy (`memoryvam bench policy`): one infer() call split by stage, and the cost per
// executed action once action chunking replans only every n steps (frames in between are still encoded and
// appended to the memory). Built from a preset with fresh weights (latency does not depend on training) and the
// Cue Gate held shut, on synthetic plain-tensor observations.
#include <cstdint>
#include <string>
#include <vector>

#include "memoryvam/core/config.h"
#include "memoryvam/core/op_census.h"
#include "memoryvam/policy/policy.h"

namespace mvam::policy {

struct PolicyBenchOptions {
  /// Untimed infer() calls before measuring.
  int64_t warmup = 3;
  /// Timed infer() calls (medians reported).
  int64_t calls = 20;
  /// Control steps of the chunked episode.
  int64_t episode_steps = 64;
  /// Environments in lockstep (one batched call).
  int64_t num_envs = 1;
  /// Intra-op threads for libtorch (0 = leave libtorch's default).
  int64_t threads = 0;
  /// The BLAS's own threads (0 = leave them as they are). One, as `memoryvam serve` runs: with the runtime's
  /// linears on packed_linear, a second BLAS thread only spins beside the convolutions (bench/README.md).
  int64_t blas_threads = 1;
};

struct PolicyBenchResult {
  std::string backbone, variant;
  std::string device;  ///< run.device, e.g. "cpu" or "cuda:0"
  int64_t num_envs = 1, horizon = 0, replan_every = 0, parameters = 0, threads = 0;
  int64_t batch_threads = 1;  ///< threads a batched call splits its environments over (policy.batch_threads)
  int64_t blas_threads = 0;   ///< as the BLAS reports them (0: it does not)
  /// Memory of the packed weight copies the calls made (nn::packed_weight_cache_stats): the kernels' extra memory.
  int64_t packed_weights = 0, packed_weight_bytes = 0;
  /// Median per stage over the timed calls (each stage's own median; total_ms is the median total).
  StageTiming median_call;
  double p90_call_ms = 0;
  double p99_call_ms = 0;  ///< with --calls < 100 this is the slowest call
  /// Median process CPU time of one infer() call (less sensitive than wall time to other jobs on a shared
  /// machine; equals wall time for one uncontended thread).
  double median_call_cpu_ms = 0;
  /// Median of observe-only steps (frame encoder + memory append).
  double median_observe_ms = 0;
  /// Wall time of the chunked episode divided by its executed actions (per environment step).
  double ms_per_action = 0;
  /// Process CPU time of the chunked episode per executed action.
  double cpu_ms_per_action = 0;
  int64_t episode_steps = 0, episode_replans = 0;
  /// What one more infer() call (untimed) asked of the machine, by stage scope (kScope* of policy.h).
  core::OpCensus call_census;
  /// The machine's matmul rate with the same threads (nn::measure_best_matmul_peak), the stages' yardstick.
  double matmul_peak_gflops = 0;
};

/// One stage of a call as the benchmark reports it: its median time and what it asked of the machine.
struct PolicyStageFigures {
  std::string name;   ///< "frame encoder", "backbone", …
  double ms = 0;      ///< median over the timed calls
  core::OpTally work; ///< from the census call
  double gflops() const { return ms > 0 ? work.flops / ms / 1e6 : 0.0; }
};

/// The stages of `r` in call order, with their figures.
std::vector<PolicyStageFigures> policy_stage_figures(const PolicyBenchResult& r);

PolicyBenchResult bench_policy(const core::Config& cfg, const PolicyBenchOptions& options = {});

}  // namespace mvam::policy
