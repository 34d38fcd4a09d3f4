#pragma once
// One training step shared by the ranks of a process group: each rank computes its rows of the global batch
// (core::BatchShard), then the gradients are averaged in buckets, so every rank takes the same optimizer step and
// the replicas stay identical. What the ranks must agree on besides the gradients (the loss, whether to stop, the
// logged metrics) goes through the small collectives below.
//
//   mvam::dist::DataParallel dp(group, trainable_parameters);
//   { core::BatchShardGuard shard(dp.shard()); loss = compute_loss(step); }
//   loss.backward();
//   dp.average_gradients();                    // then the optimizer step, the same on every rank
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/dist/process_group.h"

namespace mvam::dist {

class DataParallel {
 public:
  /// `parameters`: the tensors whose gradients are averaged (the optimizer's, in a fixed order on every rank).
  DataParallel(std::shared_ptr<ProcessGroup> group, std::vector<at::Tensor> parameters,
               int64_t bucket_bytes = int64_t{32} << 20);

  int rank() const { return group_->rank(); }
  int size() const { return group_->size(); }
  ProcessGroup& group() { return *group_; }

  /// This rank's rows of the global batch, with the all-reduce that data-dependent loss normalisers need.
  core::BatchShard shard() const;
  /// Averages every parameter's gradient over the ranks, in buckets of about bucket_bytes. A parameter that has a
  /// gradient on some ranks only gets zeros on the others first; one with a gradient nowhere keeps none.
  void average_gradients();
  /// The mean over the ranks of each value (every rank passes the same number of values).
  std::vector<double> mean(const std::vector<double>& values);
  /// True on every rank when `flag` is true on any.
  bool any(bool flag);
  /// Throws mvam::Error unless every rank holds the same values in `tensors` (e.g. the weights at the start):
  /// `what` names them in the message.
  void check_same(const std::vector<at::Tensor>& tensors, const std::string& what);
  /// Seconds this rank has spent in collectives.
  double comm_seconds() const { return group_->comm_seconds(); }

 private:
  std::shared_ptr<ProcessGroup> group_;
  std::vector<at::Tensor> params_;
  /// Parameter indices of each bucket, in order.
  std::vector<std::vector<size_t>> buckets_;
};

}  // namespace mvam::dist
