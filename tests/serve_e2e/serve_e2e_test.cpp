// `memoryvam serve` end to end: the built binary on a free port with a tiny checkpoint made here, driven by
// scripts/policy_client.py (tests/serve_e2e/e2e_client.py), then stopped with SIGTERM.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <fcntl.h>
#include <fstream>
#include <sstream>
#include <thread>

#include "memoryvam/core/config.h"
#include "memoryvam/policy/policy.h"
#include "serve/tiny_policy.h"
#include "support/temp_dir.h"
#include "support/fixture.h"

namespace {

using mvam::test::kBowl;
const std::string kKey = "e2e-Secret-Key-1234";

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Starts `memoryvam ARGS...` with stdout and stderr into `log`; returns the pid.
pid_t spawn(const std::vector<std::string>& args, const std::string& log) {
  // Everything allocated before fork(): this process has libtorch's threads, so the child may only exec.
  std::vector<char*> argv{const_cast<char*>(MVAM_CLI)};
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(fd, 1);
    dup2(fd, 2);
    execv(MVAM_CLI, argv.data());
    _exit(127);
  }
  close(fd);
  return pid;
}

// Waits for the child to exit; -1 on timeout (the child is then killed).
int wait_exit(pid_t pid, double seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000));
  while (std::chrono::steady_clock::now() < deadline) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

std::string run_capture(const std::string& cmd, int& exit_code) {
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  std::string out;
  std::array<char, 4096> buf{};
  while (size_t n = fread(buf.data(), 1, buf.size(), p)) out.append(buf.data(), n);
  const int status = pclose(p);
  exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

class ServeEndToEnd : public ::testing::Test {
 protected:
  void SetUp() override {
    mvam::test::serve_tiny_policy().save(dir_.file("policy.safetensors"));
    std::ofstream(dir_.file("key")) << kKey << "\n";
  }
  mvam::test::TempDir dir_;
};

}  // namespace

TEST_F(ServeEndToEnd, PythonClientAgainstTheBuiltServerThenSigtermDrains) {
  const std::string log = dir_.file("serve.log");
  const pid_t pid = spawn({"serve", "--checkpoint", dir_.file("policy.safetensors"), "--port", "0", "--api-key-file",
                           dir_.file("key")}, log);
  // The port is printed once the checkpoint is loaded and the socket listens.
  int port = 0;
  const std::string marker = "listening on 127.0.0.1:";
  for (int i = 0; i < 1200 && port == 0; ++i) {
    const std::string text = read_file(log);
    const auto at = text.find(marker);
    if (at != std::string::npos && text.find('\n', at) != std::string::npos) port = std::stoi(text.substr(at + marker.size()));
    int status = 0;
    if (port == 0 && waitpid(pid, &status, WNOHANG) == pid) FAIL() << "server exited early:\n" << read_file(log);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_GT(port, 0) << read_file(log);

  int rc = -1;
  const std::string out = run_capture(std::string(MVAM_PYTHON) + " " + MVAM_SOURCE_DIR + "/tests/serve_e2e/e2e_client.py " +
                                          std::to_string(port) + " " + dir_.file("key") + " '" + kBowl + "'", rc);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("e2e ok"), std::string::npos) << out;

  // An open idle connection must not keep SIGTERM from draining.
  int idle_rc = -1;
  std::thread idle([&] {
    run_capture(std::string(MVAM_PYTHON) + " -c \"import asyncio, websockets\n"
                "async def m():\n"
                "  ws = await websockets.connect('ws://127.0.0.1:" + std::to_string(port) + "', extra_headers={'Authorization': 'Api-Key " + kKey + "'})\n"
                "  await ws.recv()\n"
                "  try:\n"
                "    await ws.recv()\n"
                "  except websockets.exceptions.ConnectionClosed as e:\n"
                "    assert ws.close_code == 1001, ws.close_code\n"
                "asyncio.run(m())\"", idle_rc);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  kill(pid, SIGTERM);
  EXPECT_EQ(wait_exit(pid, 30), 0) << read_file(log);
  idle.join();
  EXPECT_EQ(idle_rc, 0) << "the idle connection should be closed with 1001 (going away)";
  const std::string text = read_file(log);
  EXPECT_NE(text.find("stopped"), std::string::npos) << text;
  EXPECT_NE(text.find("missing or wrong API key"), std::string::npos) << text;  // the refusals are logged...
  EXPECT_EQ(text.find(kKey), std::string::npos) << "the API key must never be logged:\n" << text;  // ...the key never
}

TEST_F(ServeEndToEnd, BindingBeyondLoopbackNeedsAnExplicitFlag) {
  int rc = -1;
  const std::string out = run_capture(std::string(MVAM_CLI) + " serve --checkpoint " + dir_.file("policy.safetensors") +
                                          " --host 0.0.0.0 --port 0", rc);
  EXPECT_EQ(rc, 1) << out;
  EXPECT_NE(out.find("--allow-remote"), std::string::npos) << out;
}
