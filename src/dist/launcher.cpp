#include "memoryvam/dist/launcher.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <fstream>

#include <spdlog/spdlog.h>

#include "memoryvam/core/child_processes.h"
#include "memoryvam/core/error.h"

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
  spdlog::info("launching {} ranks on 127.0.0.1:{}", nproc, port);
  std::vector<core::ChildCommand> ranks;
  for (int r = 0; r < nproc; ++r) {
    core::ChildCommand c;
    c.argv = argv;
    c.executable = "/proc/self/exe";
    c.label = "rank " + std::to_string(r);
    c.env = {{"RANK", std::to_string(r)},
             {"LOCAL_RANK", std::to_string(r)},
             {"WORLD_SIZE", std::to_string(nproc)},
             {"MASTER_ADDR", "127.0.0.1"},
             {"MASTER_PORT", std::to_string(port)}};
    for (auto& e : core::one_compute_thread_env()) c.env.push_back(std::move(e));
    ranks.push_back(std::move(c));
  }
  // A rank that fails leaves the others waiting on it: they get grace_s, then are killed.
  const core::ChildrenResult r = core::run_children(ranks, {true, grace_s});
  return r.first_failed < 0 ? 0 : r.codes[static_cast<size_t>(r.first_failed)];
}

}  // namespace mvam::dist
