#pragma once
// Runs commands as child processes side by side and supervises them: the `--nproc` launcher's ranks
// (dist/launcher.h) and the reproduce's lanes (eval/pipeline.h).
//
//   std::vector<mvam::core::ChildCommand> cmds = {{{"memoryvam", "reproduce", "--lane", "unet"}, "/proc/self/exe", env, "unet", true}};
//   mvam::core::ChildrenResult r = mvam::core::run_children(cmds, {});   // r.codes: 0, or 128 + signal, per command
//
// Each child runs in a process group of its own, so a terminal's Ctrl-C reaches only this process, which passes
// SIGINT or SIGTERM on to every running child's group exactly once (each then stops cleanly: interrupt.h); a second
// signal kills every running child's group at once (SIGKILL), and a third ends this process. A kill reaches the
// child's own children too, which would otherwise keep its output pipe open. With
// prefix_output, the child's stdout and stderr come through a pipe and every line is printed to stderr as
// "[label] line", so the output of commands that run side by side stays readable.
#include <string>
#include <vector>

namespace mvam::core {

struct ChildEnv {
  std::string name, value;
  /// false: keep a value the environment already has (a user's own thread counts win).
  bool overwrite = true;
};

/// OMP_NUM_THREADS = OPENBLAS_NUM_THREADS = 1 unless the user set them: processes that share the cores each
/// compute on one thread, as torchrun's ranks do (N processes x all cores oversubscribes).
std::vector<ChildEnv> one_compute_thread_env();

struct ChildCommand {
  /// The child's argv; argv[0] is what `ps` shows.
  std::vector<std::string> argv;
  /// The file execv runs; empty: argv[0]. "/proc/self/exe" reruns this program.
  std::string executable;
  std::vector<ChildEnv> env;
  /// Names the child in messages ("rank 1", "unet").
  std::string label;
  /// Print the child's output lines as "[label] line" on stderr; false: it writes to this process's stdout / stderr.
  bool prefix_output = false;
};

struct SuperviseOptions {
  /// When a child fails, kill the others after grace_s (ranks that cannot go on without it); false lets them
  /// finish (independent work).
  bool stop_others_on_failure = true;
  double grace_s = 10.0;
};

struct ChildrenResult {
  /// Each command's exit code, in order: 128 + signal when a signal ended it, 127 when it could not be executed.
  std::vector<int> codes;
  /// The command that failed first in time, or -1 when all exited 0.
  int first_failed = -1;
};

/// Starts every command at once and waits for all of them. Throws mvam::Error when a process or pipe cannot be made.
ChildrenResult run_children(const std::vector<ChildCommand>& commands, const SuperviseOptions& options);

}  // namespace mvam::core
