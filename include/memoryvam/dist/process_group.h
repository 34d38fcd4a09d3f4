#pragma once
// The processes of a data-parallel run, joined through PyTorch's own distributed engine (c10d): rendezvous at
// rank 0's TCPStore, collectives through ProcessGroupGloo for CPU tensors and ProcessGroupNCCL for CUDA tensors
// (when libtorch was built with NCCL).
//
//   auto group = mvam::dist::ProcessGroup::connect(world);          // blocks until every rank has joined
//   std::vector<at::Tensor> grads = ...;
//   group->all_reduce_sum(grads);                                     // in place, on every rank
//   group->barrier();
//
// Every collective must be called by every rank in the same order. A rank that dies or stops answering makes the
// others' next collective throw mvam::Error (a closed connection is seen at once; a silent peer after `timeout`),
// so a broken run exits with an error instead of hanging.
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "memoryvam/dist/world.h"

namespace mvam::dist {

struct GroupOptions {
  /// How long a collective (and the rendezvous) waits for the other ranks.
  std::chrono::milliseconds timeout{std::chrono::minutes(5)};
  /// "cpu" (Gloo) or "cuda" (NCCL): the device of the tensors the collectives get.
  std::string device = "cpu";
};

class ProcessGroup {
 public:
  /// Joins the world: rank 0 serves the store at master_addr:master_port, the others connect to it. Throws
  /// mvam::Error when the rendezvous fails within the timeout or the device's backend is not built in.
  static std::shared_ptr<ProcessGroup> connect(const World& world, const GroupOptions& options = {});
  ~ProcessGroup();

  int rank() const { return world_.rank; }
  int size() const { return world_.size; }

  /// Sums each tensor over the ranks, in place (one collective per contiguous tensor).
  void all_reduce_sum(std::vector<at::Tensor>& tensors);
  /// The sum of `t` over the ranks (a new tensor; `t` is unchanged).
  at::Tensor sum(const at::Tensor& t);
  /// Returns when every rank has called it.
  void barrier();
  /// Seconds spent inside collectives so far (for a step's communication share).
  double comm_seconds() const { return comm_seconds_; }

 private:
  struct Impl;
  ProcessGroup(World world, std::unique_ptr<Impl> impl);
  World world_;
  std::unique_ptr<Impl> impl_;
  double comm_seconds_ = 0.0;
};

}  // namespace mvam::dist
