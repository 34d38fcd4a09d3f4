// memoryvam bench policy: per-call latency of the closed-loop policy by stage, and per executed action with
// action chunking (library: policy/policy_bench.h).
#include <cstdio>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "memoryvam/policy/policy_bench.h"

namespace mvam::cli {

void add_bench_policy_command(CLI::App& app) {
  CLI::App* bench = bench_group(app);
  auto* cmd = bench->add_subcommand("policy", "policy latency per control step by stage, and per action with chunking");
  auto opts = std::make_shared<PresetOptions>();
  auto bo = std::make_shared<policy::PolicyBenchOptions>();
  auto json = std::make_shared<bool>(false);
  opts->add_to(cmd, "small");
  cmd->add_option("--calls", bo->calls, "timed infer() calls (medians reported)")->capture_default_str();
  cmd->add_option("--warmup", bo->warmup, "untimed calls first")->capture_default_str();
  cmd->add_option("--steps", bo->episode_steps, "control steps of the chunked episode")->capture_default_str();
  cmd->add_option("--envs", bo->num_envs, "environments in lockstep (one batched call)")->capture_default_str();
  cmd->add_option("--threads", bo->threads, "libtorch intra-op threads (0: default)")->capture_default_str();
  cmd->add_option("--blas-threads", bo->blas_threads,
                  "BLAS threads (0: as the process has them: OPENBLAS_NUM_THREADS, else 1), as serve's option")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, int64_t{256}));
  cmd->add_flag("--json", *json, "print JSON instead of a table");
  cmd->callback([opts, bo, json] {
    const auto r = policy::bench_policy(opts->resolve(), *bo);
    const auto& m = r.median_call;
    if (*json) {
      nlohmann::json out{{"preset", opts->preset},       {"backbone", r.backbone},
                         {"device", r.device},
                         {"variant", r.variant},         {"num_envs", r.num_envs},
                         {"threads", r.threads},         {"batch_threads", r.batch_threads},
                         {"blas_threads", r.blas_threads}, {"parameters", r.parameters},
                         {"packed_weights", r.packed_weights}, {"packed_weight_mb", r.packed_weight_bytes / 1e6},
                         {"horizon", r.horizon},         {"replan_every", r.replan_every},
                         {"median_ms", {{"preprocess", m.preprocess_ms}, {"frame_encoder", m.frame_encoder_ms},
                                        {"memory", m.memory_ms}, {"backbone", m.backbone_ms},
                                        {"action", m.action_ms}, {"gate", m.gate_ms},
                                        {"postprocess", m.postprocess_ms}, {"total", m.total_ms}}},
                         {"p90_call_ms", r.p90_call_ms}, {"p99_call_ms", r.p99_call_ms}, {"median_call_cpu_ms", r.median_call_cpu_ms}, {"median_observe_ms", r.median_observe_ms},
                         {"ms_per_action", r.ms_per_action}, {"cpu_ms_per_action", r.cpu_ms_per_action}, {"episode_steps", r.episode_steps},
                         {"episode_replans", r.episode_replans},
                         {"matmul_peak_gflops", r.matmul_peak_gflops}};
      for (const auto& st : policy::policy_stage_figures(r))
        out["census"][st.name] = {{"operators", st.work.ops}, {"gflop", st.work.flops / 1e9},
                                  {"operand_mb", st.work.bytes / 1e6}, {"gflops_per_s", st.gflops()}};
      std::printf("%s\n", out.dump(2).c_str());
      return;
    }
    std::printf("policy latency: preset %s, backbone %s, variant %s, %s, %lld env(s), %lld intra-op threads, %lld batch "
                "threads, %lld BLAS threads, %.2fM parameters\n",
                opts->preset.c_str(), r.backbone.c_str(), r.variant.c_str(), r.device.c_str(), static_cast<long long>(r.num_envs),
                static_cast<long long>(r.threads), static_cast<long long>(r.batch_threads),
                static_cast<long long>(r.blas_threads), r.parameters / 1e6);
    std::printf("packed weight copies (nn/packed_linear.h): %lld weights, %.2f MB\n",
                static_cast<long long>(r.packed_weights), r.packed_weight_bytes / 1e6);
    std::printf("infer() per call, median ms: preprocess %.2f | frame encoder %.2f | memory %.2f | backbone %.2f | "
                "action %.2f | gate %.2f | postprocess %.2f | total %.2f (p90 %.2f, p99 %.2f; CPU time %.2f)\n",
                m.preprocess_ms, m.frame_encoder_ms, m.memory_ms, m.backbone_ms, m.action_ms, m.gate_ms,
                m.postprocess_ms, m.total_ms, r.p90_call_ms, r.p99_call_ms, r.median_call_cpu_ms);
    std::printf("one call's work by stage (operators called, FLOPs of its matrix products and convolutions, their "
                "operand bytes; rate over the stage's median time; matmul peak here %.1f GFLOP/s, the faster of libtorch's and packed_linear):\n",
                r.matmul_peak_gflops);
    for (const auto& st : policy::policy_stage_figures(r))
      std::printf("  %-14s %7.2f ms %6lld operators %8.4f GFLOP %7.1f GFLOP/s %8.2f MB\n", st.name.c_str(), st.ms,
                  static_cast<long long>(st.work.ops), st.work.flops / 1e9, st.gflops(), st.work.bytes / 1e6);
    std::printf("chunked episode: %lld steps, %lld replans (H_a = %lld, replan every %lld), observe-only step %.2f ms, "
                "%.2f ms per executed action (CPU time %.2f)\n",
                static_cast<long long>(r.episode_steps), static_cast<long long>(r.episode_replans),
                static_cast<long long>(r.horizon), static_cast<long long>(r.replan_every), r.median_observe_ms,
                r.ms_per_action, r.cpu_ms_per_action);
  });
}

}  // namespace mvam::cli
