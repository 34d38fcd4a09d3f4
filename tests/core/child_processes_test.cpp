// Child processes side by side: exit codes, prefixed output, environment, stop-signal forwarding, a second stop
// signal, failure policy.
#include "memoryvam/core/child_processes.h"

#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <thread>

#include <unistd.h>

#include "memoryvam/core/interrupt.h"

namespace mvam::core {
namespace {

ChildCommand shell(const std::string& script, const std::string& label, bool prefix = true) {
  return ChildCommand{{"/bin/sh", "-c", script}, "", {}, label, prefix};
}

TEST(ChildProcesses, CodesAreInOrderAndTheFirstFailureInTimeIsNamed) {
  const auto r = run_children({shell("sleep 0.3; exit 3", "slow"), shell("exit 0", "ok"), shell("exit 5", "fast")},
                              {/*stop_others_on_failure=*/false, 0.0});
  EXPECT_EQ(r.codes, (std::vector<int>{3, 0, 5}));
  EXPECT_EQ(r.first_failed, 2);
  const auto none = run_children({shell("exit 0", "a")}, {});
  EXPECT_EQ(none.first_failed, -1);
  EXPECT_EQ(run_children({{{"/no/such/program"}, "", {}, "missing", false}}, {}).codes, std::vector<int>{127});
  // argv[0] is the name the child sees; the executable is what runs.
  EXPECT_EQ(run_children({{{"named", "-c", "test \"$0\" = named"}, "/bin/sh", {}, "named", false}}, {}).codes,
            std::vector<int>{0});
}

TEST(ChildProcesses, EveryOutputLineComesPrefixedWithItsLabel) {
  testing::internal::CaptureStderr();
  run_children({shell("echo one; echo two >&2; printf 'no newline'", "left"), shell("echo three", "right")}, {});
  const std::string err = testing::internal::GetCapturedStderr();
  for (const char* line : {"[left] one\n", "[left] two\n", "[left] no newline\n", "[right] three\n"})
    EXPECT_NE(err.find(line), std::string::npos) << line << " in:\n" << err;
}

TEST(ChildProcesses, EnvironmentIsSetButAUsersValueCanWin) {
  ::setenv("MVAM_TEST_KEPT", "user", 1);
  ::setenv("MVAM_TEST_REPLACED", "user", 1);
  ChildCommand c = shell(R"(test "$MVAM_TEST_KEPT" = user && test "$MVAM_TEST_REPLACED" = ours && test "$MVAM_TEST_NEW" = new)",
                         "env");
  c.env = {{"MVAM_TEST_KEPT", "ours", false}, {"MVAM_TEST_REPLACED", "ours", true}, {"MVAM_TEST_NEW", "new", false}};
  EXPECT_EQ(run_children({c}, {}).codes, std::vector<int>{0});
  ::unsetenv("MVAM_TEST_KEPT");
  ::unsetenv("MVAM_TEST_REPLACED");
}

TEST(ChildProcesses, AFailureStopsTheOthersOnlyWhenAsked) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto stopped = run_children({shell("exit 2", "dies"), shell("sleep 30", "waits")}, {true, 0.2});
  EXPECT_EQ(stopped.codes, (std::vector<int>{2, 128 + SIGKILL}));
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 10.0);
  const auto kept = run_children({shell("exit 2", "dies"), shell("sleep 0.5; exit 0", "finishes")}, {false, 0.0});
  EXPECT_EQ(kept.codes, (std::vector<int>{2, 0}));
}

TEST(ChildProcesses, AStopSignalIsPassedOnToEveryChildOnce) {
  // Each child counts the SIGINTs it gets and exits 10 + that count once it has one.
  const std::string script = "n=0; trap 'n=$((n+1))' INT; while [ $n -eq 0 ]; do sleep 0.05; done; sleep 0.3; exit $((10+n))";
  std::thread stopper([] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    request_stop_for_test(SIGINT);
  });
  const auto r = run_children({shell(script, "a"), shell(script, "b")}, {false, 0.0});
  stopper.join();
  request_stop_for_test(0);
  EXPECT_EQ(r.codes, (std::vector<int>{11, 11}));
}

TEST(ChildProcesses, ASecondStopSignalKillsChildrenThatIgnoreTheFirst) {
  // Children that ignore SIGINT would run on; the second signal kills them (SIGKILL: 128 + 9) well before they end.
  // Real signals through main()'s handlers: without the deferral, the second one would end this test program.
  install_stop_handlers();
  std::thread stopper([] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    ::kill(::getpid(), SIGINT);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    ::kill(::getpid(), SIGINT);
  });
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = run_children({shell("trap '' INT; sleep 30", "a"), shell("trap '' INT; sleep 30", "b")}, {false, 0.0});
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  stopper.join();
  EXPECT_EQ(stop_count(), 2);
  request_stop_for_test(0);
  EXPECT_EQ(r.codes, (std::vector<int>{137, 137}));
  EXPECT_LT(waited, 10.0);
}

}  // namespace
}  // namespace mvam::core
