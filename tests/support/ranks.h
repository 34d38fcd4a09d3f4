#pragma once
// Data-parallel tests: a world of N ranks as N forked copies of the test process, meeting on 127.0.0.1.
//
//   auto codes = mvam::test::run_ranks(2, [&](int rank, const dist::World& w) { ...; return 0; });
//   EXPECT_EQ(codes, (std::vector<int>{0, 0}));
//
// Each child runs fn and leaves with _exit (no gtest teardown, no atexit hooks); an exception out of fn prints
// its message and exits 1. A rank still running after the deadline is killed and reported as -1.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <exception>
#include <functional>
#include <thread>
#include <vector>

#include "memoryvam/dist/launcher.h"
#include "memoryvam/dist/world.h"

namespace mvam::test {

inline std::vector<int> run_ranks(int n, const std::function<int(int, const dist::World&)>& fn,
                                  double deadline_s = 300.0) {
  const int port = dist::free_port();
  std::fflush(nullptr);  // nothing buffered is written twice
  std::vector<pid_t> pids;
  for (int r = 0; r < n; ++r) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      dist::World w;
      w.rank = r;
      w.size = n;
      w.local_rank = r;
      w.master_port = port;
      int code = 1;
      try {
        code = fn(r, w);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "rank %d: %s\n", r, e.what());
      }
      std::fflush(nullptr);
      ::_exit(code);
    }
    pids.push_back(pid);
  }
  std::vector<int> codes(static_cast<size_t>(n), -1);
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(deadline_s);
  size_t left = pids.size();
  while (left > 0 && std::chrono::steady_clock::now() < end) {
    int status = 0;
    const pid_t done = ::waitpid(-1, &status, WNOHANG);
    if (done <= 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      continue;
    }
    for (size_t i = 0; i < pids.size(); ++i)
      if (pids[i] == done) {
        codes[i] = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
        pids[i] = -1;
        --left;
      }
  }
  for (pid_t p : pids)
    if (p > 0) {
      ::kill(p, SIGKILL);
      ::waitpid(p, nullptr, 0);
    }
  return codes;
}

}  // namespace mvam::test
