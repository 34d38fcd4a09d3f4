#include "memoryvam/policy/policy_bench.h"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <functional>
#include <vector>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/system_info.h"
#include "memoryvam/nn/packed_linear.h"
#include "memoryvam/policy/action_chunker.h"

namespace mvam::policy {

namespace {
const char* kInstruction = "pick up the bowl and place it back on the plate";

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[std::min(v.size() - 1, static_cast<size_t>(q * v.size()))];
}

// A moving bright square on a plain background, plus drifting proprio.
std::vector<PolicyObservation> observations(int64_t step, int64_t envs, int64_t side, int64_t proprio_dim) {
  std::vector<PolicyObservation> out;
  for (int64_t e = 0; e < envs; ++e) {
    at::Tensor img = torch::full({side, side, 3}, 50 + 10 * e, torch::kByte);
    const int64_t w = std::max<int64_t>(side / 4, 1), x = (2 * step + 5 * e) % std::max<int64_t>(side - w, 1);
    img.slice(0, side / 3, side / 3 + w).slice(1, x, x + w).fill_(220);
    at::Tensor proprio = proprio_dim > 0 ? torch::linspace(-0.5, 0.5, proprio_dim) + 0.01 * step : at::Tensor();
    out.push_back({img, proprio});
  }
  return out;
}
}  // namespace

PolicyBenchResult bench_policy(const core::Config& cfg, const PolicyBenchOptions& options) {
  if (options.calls < 1 || options.episode_steps < 1 || options.num_envs < 1 || options.warmup < 0)
    throw Error("bench policy: calls, episode steps and environments must be positive");
  if (options.threads > 0) torch::set_num_threads(static_cast<int>(options.threads));
  if (options.blas_threads > 0 && !core::set_blas_threads(static_cast<int>(options.blas_threads)))
    throw Error("bench policy: this BLAS has no thread setting; run with --blas-threads 0");
  Policy policy = Policy::from_config(cfg, {kInstruction});
  if (policy.model()->cue_gate) {
    // Hold the gate shut so the chunked episode runs its full length.
    torch::NoGradGuard no_grad;
    policy.model()->cue_gate->fc2->weight.zero_();
    policy.model()->cue_gate->fc2->bias.fill_(-50.0);
  }
  const int64_t B = options.num_envs, side = policy.processor().options().image_height();
  const int64_t P = policy.processor().options().proprio_dim();
  const std::vector<std::string> instr(B, kInstruction);

  PolicyBenchResult r;
  r.backbone = policy.model()->kind;
  r.variant = cfg.get<std::string>("run.variant");
  r.device = policy.model()->device().str();
  r.num_envs = B;
  r.horizon = policy.horizon();
  r.replan_every = policy.config().replan_every;
  r.parameters = core::count_parameters(*policy.model());
  r.threads = torch::get_num_threads();
  r.batch_threads = policy.batch_threads();
  r.blas_threads = core::blas_threads();

  // Full infer() calls, one per control step of a fresh episode.
  policy.reset(B);
  for (int64_t i = 0; i < options.warmup; ++i) policy.infer_batch(observations(i, B, side, P), instr);
  std::vector<std::vector<double>> stage(8);
  std::vector<double> totals, cpu;
  for (int64_t i = 0; i < options.calls; ++i) {
    const auto obs = observations(options.warmup + i, B, side, P);
    const std::clock_t c0 = std::clock();
    const StageTiming t = policy.infer_batch(obs, instr).timing;
    cpu.push_back(1000.0 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC);
    const double v[8] = {t.preprocess_ms, t.frame_encoder_ms, t.memory_ms, t.backbone_ms,
                         t.action_ms,     t.gate_ms,          t.postprocess_ms, t.total_ms};
    for (int k = 0; k < 8; ++k) stage[k].push_back(v[k]);
    totals.push_back(t.total_ms);
  }
  StageTiming& m = r.median_call;
  m.preprocess_ms = median(stage[0]);
  m.frame_encoder_ms = median(stage[1]);
  m.memory_ms = median(stage[2]);
  m.backbone_ms = median(stage[3]);
  m.action_ms = median(stage[4]);
  m.gate_ms = median(stage[5]);
  m.postprocess_ms = median(stage[6]);
  m.total_ms = median(stage[7]);
  const nn::PackedWeightCacheStats packed = nn::packed_weight_cache_stats();
  r.packed_weights = packed.weights;
  r.packed_weight_bytes = packed.bytes;
  r.p90_call_ms = quantile(totals, 0.9);
  r.p99_call_ms = quantile(totals, 0.99);
  r.median_call_cpu_ms = median(cpu);
  // One more call, counted (the callbacks would distort a timed one), and the yardstick for its rates.
  const auto counted = observations(options.warmup + options.calls, B, side, P);
  // On the caller's thread alone: a census does not see the batch threads' operators (core/row_workers.h).
  const int64_t batch_threads = policy.config().batch_threads;
  policy.set_batch_threads(1);
  r.call_census = core::take_op_census([&] { policy.infer_batch(counted, instr); });
  policy.set_batch_threads(batch_threads);
  r.matmul_peak_gflops = nn::measure_best_matmul_peak(policy.model()->device()).gflops;

  // A chunked episode: replan every n steps, observe in between.
  ActionChunker chunker(policy, B, options.episode_steps, 0);
  std::vector<double> observe_ms;
  const auto t0 = std::chrono::steady_clock::now();
  const std::clock_t c0 = std::clock();
  while (!chunker.all_done()) {
    const ChunkStep s = chunker.step(observations(chunker.steps(), B, side, P), instr);
    if (s.replanned) ++r.episode_replans;
    else observe_ms.push_back(s.timing.total_ms);
  }
  const double wall = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  const double cpu_total = 1000.0 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  r.episode_steps = chunker.steps();
  r.cpu_ms_per_action = cpu_total / static_cast<double>(r.episode_steps);
  r.ms_per_action = wall / static_cast<double>(r.episode_steps);
  r.median_observe_ms = median(observe_ms);
  return r;
}

std::vector<PolicyStageFigures> policy_stage_figures(const PolicyBenchResult& r) {
  const StageTiming& m = r.median_call;
  struct Row {
    const char* name;
    const char* scope;
    double ms;
  };
  const Row rows[] = {{"preprocess", kScopePreprocess, m.preprocess_ms},
                      {"frame encoder", kScopeFrameEncoder, m.frame_encoder_ms},
                      {"memory", kScopeMemory, m.memory_ms},
                      {"backbone", kScopeBackbone, m.backbone_ms},
                      {"action", kScopeAction, m.action_ms},
                      {"gate", kScopeGate, m.gate_ms},
                      {"postprocess", kScopePostprocess, m.postprocess_ms}};
  std::vector<PolicyStageFigures> out;
  for (const Row& row : rows) out.push_back({row.name, row.ms, r.call_census.scope(row.scope)});
  return out;
}

}  // namespace mvam::policy
