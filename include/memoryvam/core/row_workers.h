#pragma once
// Rows of one batched call computed side by side on several threads.
//
// A policy server plans many robots in one call, and the runtime's operators run on one intra-op thread (a second
// one costs more in start-up and spinning than it saves on the runtime's small operators, bench/README.md). So a
// batch uses the other cores by rows: contiguous parts of the batch, one per thread, the first on the calling
// thread. The workers are started once and sleep between calls.
//
//   core::RowWorkers workers(2);
//   workers.run(rows, [&](int part, int64_t begin, int64_t end) { out[part] = f(x.slice(0, begin, end)); });
//
// A worker runs under the caller's grad mode and inference mode; a profiler or census listening on the caller's
// thread does not see its operators (count work with one thread).
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace mvam::core {

/// The threads a batched call may use when its config says 0 ("as many as the machine gives one process"):
/// OMP_NUM_THREADS where it is set (the lanes and ranks that share a machine set it to 1), else the hardware's.
int default_row_threads();

class RowWorkers {
 public:
  /// `threads` in all, the caller's included; 1 computes every row on the caller.
  explicit RowWorkers(int threads);
  ~RowWorkers();
  RowWorkers(const RowWorkers&) = delete;
  RowWorkers& operator=(const RowWorkers&) = delete;

  int threads() const { return static_cast<int>(workers_.size()) + 1; }
  /// Parts `rows` rows are split into: min(threads, rows), at least 1.
  int parts(int64_t rows) const;
  /// fn(part, begin, end) for parts(rows) contiguous, near-equal ranges covering [0, rows); part 0 on the caller.
  /// Returns when every part is done, with the number of parts; rethrows the first part's exception, if any. While
  /// another thread's run() holds the workers, the caller computes every row itself as part 0 (and returns 1).
  using PartFn = std::function<void(int part, int64_t begin, int64_t end)>;
  int run(int64_t rows, const PartFn& fn);

 private:
  void work(int index);

  std::vector<std::thread> workers_;
  std::mutex busy_;  // held by the run() in progress
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  const PartFn* job_ = nullptr;
  int64_t rows_ = 0;
  int parts_ = 0;
  uint64_t generation_ = 0;  // one per run(): a worker takes each generation once
  int pending_ = 0;
  bool grad_mode_ = false, inference_mode_ = false, stop_ = false;
  std::vector<std::exception_ptr> errors_;
};

}  // namespace mvam::core
