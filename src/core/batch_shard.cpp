#include "memoryvam/core/batch_shard.h"

#include <utility>

#include "memoryvam/core/error.h"

namespace mvam::core {

namespace {

BatchShard& thread_shard() {
  thread_local BatchShard shard;
  return shard;
}

/// Draws the global batch with `draw` and keeps this shard's rows.
template <class Draw>
at::Tensor draw_rows(at::IntArrayRef sizes, Draw draw) {
  const BatchShard& s = current_batch_shard();
  if (s.count == 1) return draw(sizes);
  if (sizes.empty()) throw Error("shard random draw: a batch-row draw needs at least one dimension");
  std::vector<int64_t> global(sizes.begin(), sizes.end());
  global[0] *= s.count;
  return draw(at::IntArrayRef(global)).narrow(0, s.index * sizes[0], sizes[0]).contiguous();
}

}  // namespace

const BatchShard& current_batch_shard() { return thread_shard(); }

BatchShardGuard::BatchShardGuard(BatchShard shard) : previous_(thread_shard()) {
  if (shard.count < 1 || shard.index < 0 || shard.index >= shard.count)
    throw Error("BatchShard: index " + std::to_string(shard.index) + " of " + std::to_string(shard.count) +
                " is out of range");
  if (shard.count > 1 && !shard.sum_over_shards)
    throw Error("BatchShard: a shard of " + std::to_string(shard.count) + " needs sum_over_shards");
  thread_shard() = std::move(shard);
}

BatchShardGuard::~BatchShardGuard() { thread_shard() = std::move(previous_); }

// Drawn on the CPU, then moved: the CUDA generators are never used, so none needs checkpointing.
at::Tensor shard_randn(at::IntArrayRef sizes, c10::optional<at::Generator> generator, const at::TensorOptions& options) {
  const at::Tensor t = draw_rows(sizes, [&](at::IntArrayRef s) { return at::randn(s, generator, options.device(at::kCPU)); });
  return t.to(options.device());
}

at::Tensor shard_rand(at::IntArrayRef sizes, c10::optional<at::Generator> generator, const at::TensorOptions& options) {
  const at::Tensor t = draw_rows(sizes, [&](at::IntArrayRef s) { return at::rand(s, generator, options.device(at::kCPU)); });
  return t.to(options.device());
}

at::Tensor shard_normaliser(const at::Tensor& local) {
  const BatchShard& s = current_batch_shard();
  if (s.count == 1) return local;
  return s.sum_over_shards(local.detach()) / static_cast<double>(s.count);
}

}  // namespace mvam::core
