// memoryvam: the command-line front end. Each subcommand is registered from its own file (commands.h).
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include <c10/util/Exception.h>

#include "commands.h"
#include "memoryvam/core/allocator.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"
#include "memoryvam/core/log.h"
#include "memoryvam/core/system_info.h"

int main(int argc, char** argv) {
  // Before any tensor exists: freed tensor memory stays in the process (allocator.h says why).
  mvam::core::configure_allocator();
  mvam::core::init_logging();
  mvam::core::install_stop_handlers();
  // One BLAS thread unless the environment says otherwise: memoryvam's own kernel does the linears on one thread,
  // and a second OpenBLAS thread made every measured policy call and training step slower, not faster
  // (bench/README.md, "Training through packed_linear"; serve and bench policy take --blas-threads).
  if (const char* env = std::getenv("OPENBLAS_NUM_THREADS"); env == nullptr || *env == '\0')
    mvam::core::set_blas_threads(1);
  CLI::App app{"memoryvam: episodic memory for video-world-model robot policies"};
  app.require_subcommand(1);
  mvam::cli::add_doctor_command(app);
  mvam::cli::add_info_command(app);
  mvam::cli::add_train_command(app);
  mvam::cli::add_embed_command(app);
  mvam::cli::add_export_command(app);
#ifdef MVAM_WITH_SERVER
  mvam::cli::add_serve_command(app);
#endif
  mvam::cli::add_bench_policy_command(app);
#ifdef MVAM_WITH_SIM
  // The commands that run the simulator or the evaluation (a -DMVAM_WITH_SIM=OFF build has none of them).
  mvam::cli::add_demo_command(app);
  mvam::cli::add_reproduce_command(app);
  mvam::cli::add_eval_command(app);
  mvam::cli::add_eval_video_command(app);
  mvam::cli::add_eval_gate_command(app);
  mvam::cli::add_train_gate_command(app);
  mvam::cli::add_eval_served_command(app);
  mvam::cli::add_collect_command(app);
  mvam::cli::add_render_command(app);
  mvam::cli::add_tasks_command(app);
#endif
  mvam::cli::add_bench_memory_command(app);
  mvam::cli::add_bench_encoder_command(app);
  mvam::cli::add_bench_train_command(app);
  // CLI11 reports a misspelt command only as "A subcommand is required": name it and list the real ones.
  const auto commands = app.get_subcommands([](CLI::App* c) { return !c->get_name().empty(); });
  const bool known = argc > 1 && std::any_of(commands.begin(), commands.end(),
                                             [&](CLI::App* c) { return c->check_name(argv[1]); });
  if (argc > 1 && argv[1][0] != '-' && !known) {
    std::string names;
    for (const CLI::App* c : commands) names += (names.empty() ? "" : ", ") + c->get_name();
    std::fprintf(stderr, "memoryvam: error: unknown command '%s'; commands: %s (see `memoryvam --help`)\n", argv[1],
                 names.c_str());
    return 2;
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const mvam::core::Interrupted& e) {
    std::fprintf(stderr, "memoryvam: %s; outputs written so far are kept, temporaries removed\n", e.what());
    return e.exit_code();
  } catch (const mvam::Error& e) {
    std::fprintf(stderr, "memoryvam: error: %s\n", e.what());
    return 1;
  } catch (const c10::Error& e) {
    std::fprintf(stderr, "memoryvam: error: %s\n", e.what_without_backtrace());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "memoryvam: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
