// memoryvam serve: the policy server (serve/policy_server.h, protocol in docs/server.md).
#include <cstdio>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.h"
#include "memoryvam/core/system_info.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/serve/api_key.h"
#include "memoryvam/serve/policy_server.h"

namespace mvam::cli {

void add_serve_command(CLI::App& app) {
  struct Args {
    std::string checkpoint, host = "127.0.0.1", api_key_file;
    int64_t port = 8000, max_connections = 64, max_history = 256, blas_threads = 1;
    double idle_timeout = 300, max_message_mb = 64, batch_window_ms = 1.0;
    bool allow_remote = false;
    std::vector<std::string> overrides;
  };
  auto a = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("serve", "serve a Stage 2 checkpoint over WebSocket (openpi's wire format + memory)");
  cmd->add_option("--checkpoint", a->checkpoint, "Stage 2 checkpoint (.safetensors)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--host", a->host, "address to bind (loopback unless --allow-remote)")->capture_default_str();
  cmd->add_option("--port", a->port, "TCP port (0 = any free port; the chosen one is printed)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  cmd->add_flag("--allow-remote", a->allow_remote, "allow a --host that is not loopback (use with --api-key-file)");
  cmd->add_option("--api-key-file", a->api_key_file, "file holding the key clients must send as Authorization: Api-Key <key>")
      ->check(CLI::ExistingFile);
  cmd->add_option("--max-connections", a->max_connections, "concurrent WebSocket connections")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, int64_t{100000}));
  cmd->add_option("--idle-timeout", a->idle_timeout, "seconds a connection may stay silent")
      ->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--max-message-mb", a->max_message_mb, "largest frame accepted, MB")
      ->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--max-history-frames", a->max_history, "most frames in one observation/history_image")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, int64_t{100000}));
  cmd->add_option("--batch-window-ms", a->batch_window_ms,
                  "wait after a frame for other connections' frames to plan in the same batched call")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1000.0));
  cmd->add_option("--set", a->overrides,
                  "runtime override: policy.replan_every, policy.max_steps, policy.batch_threads, cue_gate.tau or "
                  "run.device");
  cmd->add_option("--blas-threads", a->blas_threads,
                  "BLAS threads (0 = as the process has them: OPENBLAS_NUM_THREADS, else 1); a second one makes the "
                  "policy call slower (bench/README.md)")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, int64_t{256}));
  cmd->callback([a] {
    if (a->blas_threads > 0 && !core::set_blas_threads(static_cast<int>(a->blas_threads)))
      spdlog::warn("serve: this BLAS has no thread setting; --blas-threads {} ignored", a->blas_threads);
    policy::Policy policy = policy::Policy::load(a->checkpoint, a->overrides);
    serve::wire::WireLimits limits;
    limits.max_message_bytes = static_cast<size_t>(a->max_message_mb * (1 << 20));
    limits.max_history_frames = a->max_history;
    serve::PolicyServerOptions o;
    o.host(a->host).port(static_cast<uint16_t>(a->port)).allow_remote(a->allow_remote).limits(limits)
        .idle_timeout_s(a->idle_timeout).max_connections(a->max_connections).batch_window_ms(a->batch_window_ms);
    if (!a->api_key_file.empty()) o.api_key(serve::read_api_key_file(a->api_key_file));
    serve::PolicyServer server(policy, o);
    // One parseable line on stdout (tests and scripts read the port from it); the key itself is never printed.
    fmt::print("listening on {}:{} ({}; GET /healthz for liveness)\n", a->host, server.port(),
               o.api_key().empty() ? "no API key" : "API key required");
    std::fflush(stdout);
    server.run();
    const serve::ServerStats st = server.stats();
    fmt::print("stopped: {} frame(s) over {} connection(s); {} batched plan call(s) for {} frame(s), at most {} "
               "together\n",
               st.frames, st.connections, st.plan_calls, st.planned_rows, st.largest_batch);
  });
}

}  // namespace mvam::cli
