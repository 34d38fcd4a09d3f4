#include "memoryvam/dist/launcher.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <thread>

#include <spdlog/spdlog.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"

namespace mvam::dist {

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw Error("free_port: socket() failed");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0;
  ::close(fd);
  if (!ok) throw Error("free_port: no free TCP port on 127.0.0.1");
  return ntohs(addr.sin_port);
}

std::vector<std::string> this_process_arguments() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::vector<std::string> out;
  std::string arg;
  while (std::getline(in, arg, '\0')) out.push_back(arg);
  if (out.empty()) throw Error("cannot read /proc/self/cmdline to start the ranks");
  return out;
}

int launch_local(const std::vector<std::string>& argv, int nproc, double grace_s) {
  if (nproc < 2) throw Error("launch_local: --nproc must be >= 2, got " + std::to_string(nproc));
  if (argv.empty()) throw Error("launch_local: no command");
  const int port = free_port();
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  spdlog::info("launching {} ranks on 127.0.0.1:{}", nproc, port);

  // Start the ranks, each in a process group of its own.
  std::vector<pid_t> pids;
  for (int r = 0; r < nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid < 0) {
      for (pid_t p : pids) ::kill(p, SIGKILL);
      throw Error("launch_local: fork() failed for rank " + std::to_string(r));
    }
    if (pid == 0) {
      ::setpgid(0, 0);
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", "127.0.0.1", 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      // As torchrun does: one compute thread per rank unless the user chose (N ranks × all cores oversubscribes).
      ::setenv("OMP_NUM_THREADS", "1", 0);
      ::setenv("OPENBLAS_NUM_THREADS", "1", 0);
      ::execv("/proc/self/exe", args.data());
      ::_exit(127);
    }
    pids.push_back(pid);
  }

  // Supervise: pass a stop signal on once; after the first failure give the rest grace_s, then kill them.
  int first_failure = 0;
  bool forwarded = false;
  std::vector<bool> running(pids.size(), true);
  size_t left = pids.size();
  std::chrono::steady_clock::time_point failed_at;
  while (left > 0) {
    if (!forwarded && core::stop_signal() != 0) {
      for (size_t i = 0; i < pids.size(); ++i)
        if (running[i]) ::kill(pids[i], core::stop_signal());
      forwarded = true;
    }
    if (first_failure != 0 &&
        std::chrono::duration<double>(std::chrono::steady_clock::now() - failed_at).count() > grace_s)
      for (size_t i = 0; i < pids.size(); ++i)
        if (running[i]) ::kill(pids[i], SIGKILL);
    int status = 0;
    const pid_t done = ::waitpid(-1, &status, WNOHANG);
    if (done <= 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      continue;
    }
    for (size_t i = 0; i < pids.size(); ++i) {
      if (pids[i] != done) continue;
      running[i] = false;
      --left;
      const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      if (code != 0 && first_failure == 0) {
        first_failure = code;
        failed_at = std::chrono::steady_clock::now();
        spdlog::error("rank {} exited with {}; stopping the other ranks", i, code);
      }
    }
  }
  return first_failure;
}

}  // namespace mvam::dist
