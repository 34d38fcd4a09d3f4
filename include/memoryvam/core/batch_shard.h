#pragma once
// Data-parallel training splits one global batch of B·N rows over N processes; process k computes rows
// [k·B, (k+1)·B). For the N processes to compute exactly what one process with the global batch computes, two
// things inside the library must know the split (the dist area installs it around each training step):
//
//   1. random draws whose rows are batch rows (diffusion noise and σ / t, history noise): every process draws the
//      whole global batch's values from the same generator and keeps its own rows, so all generators stay in
//      lockstep and row k·B + i gets the number it gets in a single process;
//   2. loss normalisers that depend on the data (the Cue Gate's weighted BCE divides by the total weight, L_recon
//      by the samples that have a pair): each process divides by the global normaliser / N, so the mean of the N
//      processes' gradients is the gradient of the global loss.
//
//   core::BatchShardGuard shard({rank, world, sum_over_ranks});
//   at::Tensor eps = core::shard_randn(x.sizes(), gen, x.options());     // x: [B, ...] this process's rows
//   at::Tensor loss = weighted.sum() / core::shard_normaliser(w.sum());  // scalar
//
// Without a guard (count = 1) both are exactly the plain operation, bit for bit.
#include <cstdint>
#include <functional>

#include <ATen/ATen.h>

namespace mvam::core {

/// Which rows of the global batch this process computes.
struct BatchShard {
  /// This process's position (its rank), 0 <= index < count.
  int64_t index = 0;
  /// Processes sharing the global batch (the world size).
  int64_t count = 1;
  /// Sum of a tensor over every process (an all-reduce); needed when count > 1.
  std::function<at::Tensor(const at::Tensor&)> sum_over_shards;
};

/// The shard installed on this thread (index 0 of 1 when none is).
const BatchShard& current_batch_shard();

/// Installs `shard` on this thread for the guard's lifetime (the previous one comes back after).
class BatchShardGuard {
 public:
  explicit BatchShardGuard(BatchShard shard);
  ~BatchShardGuard();
  BatchShardGuard(const BatchShardGuard&) = delete;
  BatchShardGuard& operator=(const BatchShardGuard&) = delete;

 private:
  BatchShard previous_;
};

/// at::randn(sizes) where sizes[0] is this process's row count: the global batch's draw (sizes[0]·count rows) from
/// `generator`, narrowed to this shard's rows. The draw is made on the CPU (the default CPU generator when none is
/// given) and then moved to options' device, so a run draws the same numbers on every device and a checkpoint's
/// CPU generator state is the whole of its random state.
at::Tensor shard_randn(at::IntArrayRef sizes, c10::optional<at::Generator> generator, const at::TensorOptions& options);
/// The same for at::rand (uniform in [0, 1)).
at::Tensor shard_rand(at::IntArrayRef sizes, c10::optional<at::Generator> generator, const at::TensorOptions& options);

/// A data-dependent loss normaliser (a scalar tensor, no gradient): the global one divided by the shard count, so
/// that averaging the shards' gradients gives the global loss's gradient. Unchanged without a shard.
at::Tensor shard_normaliser(const at::Tensor& local);

}  // namespace mvam::core
