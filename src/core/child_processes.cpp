#include "memoryvam/core/child_processes.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"

namespace mvam::core {

namespace {

// Copies a child's output to stderr line by line, each line prefixed with "[label] ", until the pipe closes.
void relay_lines(int fd, const std::string& label) {
  static std::mutex out;  // one whole line at a time, whichever child it comes from
  std::string pending;
  char buf[4096];
  auto emit = [&](const std::string& line) {
    std::lock_guard<std::mutex> lock(out);
    std::fputs(fmt::format("[{}] {}\n", label, line).c_str(), stderr);
    std::fflush(stderr);
  };
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    pending.append(buf, static_cast<size_t>(n));
    for (size_t eol; (eol = pending.find('\n')) != std::string::npos; pending.erase(0, eol + 1))
      emit(pending.substr(0, eol));
  }
  if (!pending.empty()) emit(pending);
  ::close(fd);
}

}  // namespace

std::vector<ChildEnv> one_compute_thread_env() {
  return {{"OMP_NUM_THREADS", "1", false}, {"OPENBLAS_NUM_THREADS", "1", false}};
}

ChildrenResult run_children(const std::vector<ChildCommand>& commands, const SuperviseOptions& options) {
  for (const auto& c : commands)
    if (c.argv.empty()) throw Error("run_children: a command without an executable");
  const DeferSecondStop defer;  // from the first fork on, a second Ctrl-C is this function's to handle
  std::vector<pid_t> pids;
  std::vector<std::thread> relays;
  auto abandon = [&](const std::string& why) {
    for (pid_t p : pids) ::kill(-p, SIGKILL);
    for (pid_t p : pids) ::waitpid(p, nullptr, 0);
    for (auto& t : relays) t.join();
    throw Error("run_children: " + why);
  };
  for (const auto& c : commands) {
    int fds[2] = {-1, -1};
    if (c.prefix_output && ::pipe2(fds, O_CLOEXEC) != 0) abandon("pipe() failed for " + c.label);
    std::vector<char*> args;
    for (const auto& a : c.argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    const pid_t pid = ::fork();
    if (pid < 0) {
      if (c.prefix_output) {
        ::close(fds[0]);
        ::close(fds[1]);
      }
      abandon("fork() failed for " + c.label);
    }
    if (pid == 0) {
      ::setpgid(0, 0);
      for (const auto& e : c.env) ::setenv(e.name.c_str(), e.value.c_str(), e.overwrite ? 1 : 0);
      if (c.prefix_output) {
        ::dup2(fds[1], STDOUT_FILENO);
        ::dup2(fds[1], STDERR_FILENO);
      }
      ::execv(c.executable.empty() ? args[0] : c.executable.c_str(), args.data());
      ::_exit(127);
    }
    ::setpgid(pid, pid);  // as the child does: whichever runs first, the group exists before it is signalled
    pids.push_back(pid);
    if (c.prefix_output) {
      ::close(fds[1]);
      relays.emplace_back(relay_lines, fds[0], c.label);
    }
  }

  // Supervise: pass a stop signal on once; a second one kills the children (they would otherwise run on without
  // their output pipe until a write ends them by SIGPIPE); after a failure (when asked to) give the rest grace_s, then
  // kill them.
  ChildrenResult r;
  r.codes.assign(pids.size(), 0);
  std::vector<bool> running(pids.size(), true);
  size_t left = pids.size();
  bool forwarded = false, killed = false;
  std::chrono::steady_clock::time_point failed_at;
  while (left > 0) {
    if (!forwarded && stop_signal() != 0) {
      for (size_t i = 0; i < pids.size(); ++i)
        if (running[i]) ::kill(-pids[i], stop_signal());
      forwarded = true;
    }
    if (!killed && stop_count() >= 2) {
      spdlog::warn("a second stop signal: killing {} at once", commands.size() == 1 ? "the child" : "the children");
      for (size_t i = 0; i < pids.size(); ++i)
        if (running[i]) ::kill(-pids[i], SIGKILL);
      killed = true;
    }
    if (r.first_failed >= 0 && options.stop_others_on_failure &&
        std::chrono::duration<double>(std::chrono::steady_clock::now() - failed_at).count() > options.grace_s)
      for (size_t i = 0; i < pids.size(); ++i)
        if (running[i]) ::kill(-pids[i], SIGKILL);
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
      r.codes[i] = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      if (r.codes[i] == 0 || r.first_failed >= 0) continue;
      r.first_failed = static_cast<int>(i);
      failed_at = std::chrono::steady_clock::now();
      spdlog::error("{} exited with {}{}", commands[i].label, r.codes[i],
                    options.stop_others_on_failure ? "; stopping the others" : "");
    }
  }
  for (auto& t : relays) t.join();
  return r;
}

}  // namespace mvam::core
