#pragma once
// `--nproc N` on one machine: the command runs as N processes of itself, ranks 0..N-1, with torchrun's environment
// (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR=127.0.0.1, MASTER_PORT=a free port), and this process supervises them.
// Like torchrun, it sets OMP_NUM_THREADS=1 and OPENBLAS_NUM_THREADS=1 for the ranks unless they are set already.
//
//   if (nproc > 1 && !World::from_env().distributed()) return mvam::dist::launch_local(argv, nproc);
//
// Each rank runs in its own process group, so a terminal's Ctrl-C reaches only the launcher, which passes SIGINT
// or SIGTERM on to every rank exactly once (each then checkpoints and exits 130 / 143). When a rank fails, the
// others see its closed connections and fail too; any rank still running after `grace_s` is killed.
#include <string>
#include <vector>

namespace mvam::dist {

/// A TCP port that was free on 127.0.0.1 a moment ago (bound to port 0, then released).
int free_port();

/// This process's command line (from /proc/self/cmdline), for the ranks to run again.
std::vector<std::string> this_process_arguments();

/// Runs `argv` (the ranks run /proc/self/exe; argv[0] is only their name) as `nproc` ranks and waits for them. Returns 0
/// when every rank exited 0, else the exit code of the first rank that failed (128 + signal for a signal). Throws
/// mvam::Error when nproc < 2 or a rank cannot be started.
int launch_local(const std::vector<std::string>& argv, int nproc, double grace_s = 10.0);

}  // namespace mvam::dist
