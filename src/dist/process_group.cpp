#include "memoryvam/dist/process_group.h"

#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef MVAM_HAVE_GLOO
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#endif
#ifdef USE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <csignal>
#include <optional>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "memoryvam/core/error.h"

namespace mvam::dist {

namespace {

using Clock = std::chrono::steady_clock;

/// The backend's own error, rewritten to say which rank saw it and what it usually means.
[[noreturn]] void rethrow(const World& w, const std::string& what, const std::exception& e) {
  std::string cause = e.what();
  if (const auto nl = cause.find('\n'); nl != std::string::npos) cause.resize(nl);
  throw Error(fmt::format("rank {} of {}: {} failed ({}); another rank died or stopped answering, see its log", w.rank,
                          w.size, what, cause));
}

}  // namespace

struct ProcessGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  /// The GPU of an NCCL group (cuda:LOCAL_RANK).
  std::optional<c10::Device> gpu;
#ifdef MVAM_HAVE_GLOO
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
#endif
#ifdef USE_C10D_NCCL
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
#endif
  /// Runs one collective and waits for it.
  template <class Fn>
  void run(Fn&& fn) {
#ifdef USE_C10D_NCCL
    if (nccl) {
      fn(*nccl)->wait();
      return;
    }
#endif
#ifdef MVAM_HAVE_GLOO
    fn(*gloo)->wait();
#else
    (void)fn;
#endif
  }
};

ProcessGroup::ProcessGroup(World world, std::unique_ptr<Impl> impl) : world_(std::move(world)), impl_(std::move(impl)) {}
ProcessGroup::~ProcessGroup() = default;

std::shared_ptr<ProcessGroup> ProcessGroup::connect(const World& world, const GroupOptions& options) {
  world.validate();
  // A peer that died leaves its sockets closed; writing to one must fail the collective with an error (EPIPE), not
  // kill this rank with SIGPIPE before it can say which rank is gone (seen: exit 141 in the dead-rank test).
  std::signal(SIGPIPE, SIG_IGN);
  auto impl = std::make_unique<Impl>();
  // Rendezvous: rank 0 serves the store and waits for the others to connect.
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(world.master_port);
    so.isServer = world.rank == 0;
    so.numWorkers = static_cast<size_t>(world.size);
    so.waitWorkers = true;
    so.timeout = options.timeout;
    impl->store = c10::make_intrusive<c10d::TCPStore>(world.master_addr, so);
  } catch (const std::exception& e) {
    throw Error(fmt::format("rank {} of {}: rendezvous at {}:{} failed within {} s ({}); check MASTER_ADDR / "
                            "MASTER_PORT and that every rank was started",
                            world.rank, world.size, world.master_addr, world.master_port,
                            options.timeout.count() / 1000, e.what()));
  }
  if (options.device == "cpu") {
#ifdef MVAM_HAVE_GLOO
    auto go = c10d::ProcessGroupGloo::Options::create();
    // One TCP device on the interface that reaches rank 0 (loopback on one machine).
    go->devices.push_back(world.master_addr == "127.0.0.1" || world.master_addr == "localhost"
                              ? c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1")
                              : c10d::ProcessGroupGloo::createDefaultDevice());
    go->timeout = options.timeout;
    try {
      impl->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(impl->store, world.rank, world.size, go);
    } catch (const std::exception& e) {
      rethrow(world, "joining the Gloo process group at " + world.master_addr + ":" +
                         std::to_string(world.master_port) + " (MASTER_ADDR / MASTER_PORT)", e);
    }
#else
    throw Error("this build has no Gloo (c10d::ProcessGroupGloo headers were not found); install libgloo-dev and "
                "rebuild to train on several CPU processes");
#endif
  } else if (options.device.rfind("cuda", 0) == 0) {
#ifdef USE_C10D_NCCL
    auto no = c10d::ProcessGroupNCCL::Options::create();
    no->timeout = options.timeout;
    impl->gpu = c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(world.local_rank));
    impl->nccl = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl->store, world.rank, world.size, no);
#else
    throw Error("this build has no NCCL process group; build against a CUDA libtorch with -DMVAM_WITH_NCCL=ON to "
                "train on several GPUs");
#endif
  } else {
    throw Error("process group device \"" + options.device + "\" must be cpu or cuda");
  }
  spdlog::debug("rank {} of {} joined at {}:{}", world.rank, world.size, world.master_addr, world.master_port);
  return std::shared_ptr<ProcessGroup>(new ProcessGroup(world, std::move(impl)));
}

void ProcessGroup::all_reduce_sum(std::vector<at::Tensor>& tensors) {
  if (tensors.empty()) return;
  const auto t0 = Clock::now();
  // One collective per tensor: a c10d allreduce over a list means one tensor per local device, not a batch.
  for (auto& t : tensors) {
    // NCCL reduces GPU tensors only: small CPU values (losses, flags) make a round trip through this rank's GPU.
    const bool via_gpu = impl_->gpu.has_value() && !t.is_cuda();
    std::vector<at::Tensor> one{via_gpu ? t.to(*impl_->gpu) : t};
    try {
      impl_->run([&](auto& pg) { return pg.allreduce(one); });
    } catch (const std::exception& e) {
      rethrow(world_, "an all-reduce", e);
    }
    if (via_gpu) t.copy_(one[0]);
  }
  comm_seconds_ += std::chrono::duration<double>(Clock::now() - t0).count();
}

at::Tensor ProcessGroup::sum(const at::Tensor& t) {
  std::vector<at::Tensor> v{t.detach().clone().contiguous()};
  all_reduce_sum(v);
  return v[0];
}

void ProcessGroup::barrier() {
  const auto t0 = Clock::now();
  try {
    impl_->run([&](auto& pg) { return pg.barrier(); });
  } catch (const std::exception& e) {
    rethrow(world_, "a barrier", e);
  }
  comm_seconds_ += std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace mvam::dist
