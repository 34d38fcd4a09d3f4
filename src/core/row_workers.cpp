#include "memoryvam/core/row_workers.h"

#include <algorithm>
#include <cstdlib>
#include <string>

#include <ATen/core/grad_mode.h>
#include <c10/core/InferenceMode.h>

#include "memoryvam/core/error.h"

namespace mvam::core {

int default_row_threads() {
  if (const char* env = std::getenv("OMP_NUM_THREADS"); env && *env) {
    const int n = std::atoi(env);
    if (n > 0) return n;
  }
  return std::max(1u, std::thread::hardware_concurrency());
}

RowWorkers::RowWorkers(int threads) {
  if (threads < 1) throw Error("RowWorkers: threads must be at least 1, got " + std::to_string(threads));
  for (int i = 1; i < threads; ++i) workers_.emplace_back([this, i] { work(i); });
}

RowWorkers::~RowWorkers() {
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  for (auto& t : workers_) t.join();
}

int RowWorkers::parts(int64_t rows) const {
  return static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(threads(), rows)));
}

namespace {
// Part `p` of `parts` over [0, rows): the first rows % parts parts have one row more.
std::pair<int64_t, int64_t> range(int p, int parts, int64_t rows) {
  const int64_t base = rows / parts, extra = rows % parts;
  const int64_t begin = p * base + std::min<int64_t>(p, extra);
  return {begin, begin + base + (p < extra ? 1 : 0)};
}
}  // namespace

int RowWorkers::run(int64_t rows, const PartFn& fn) {
  const int n = parts(rows);
  std::unique_lock<std::mutex> busy(busy_, std::try_to_lock);
  if (n == 1 || !busy.owns_lock()) {
    fn(0, 0, rows);
    return 1;
  }
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    job_ = &fn;
    rows_ = rows;
    parts_ = n;
    pending_ = n - 1;
    grad_mode_ = at::GradMode::is_enabled();
    inference_mode_ = c10::InferenceMode::is_enabled();
    errors_.assign(static_cast<size_t>(n), nullptr);
    ++generation_;
  }
  wake_.notify_all();
  try {
    const auto [begin, end] = range(0, n, rows);
    fn(0, begin, end);
  } catch (...) {
    errors_[0] = std::current_exception();
  }
  std::unique_lock<std::mutex> lock(mutex_);
  done_.wait(lock, [this] { return pending_ == 0; });
  job_ = nullptr;
  for (const auto& e : errors_)
    if (e) std::rethrow_exception(e);
  return n;
}

void RowWorkers::work(int index) {
  uint64_t seen = 0;
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    wake_.wait(lock, [&] { return stop_ || generation_ != seen; });
    if (stop_) return;
    seen = generation_;
    if (index >= parts_) continue;  // fewer rows than threads: this one sits the call out
    const PartFn& fn = *job_;
    const auto [begin, end] = range(index, parts_, rows_);
    const bool grad = grad_mode_, inference = inference_mode_;
    lock.unlock();
    std::exception_ptr error;
    try {
      c10::InferenceMode inference_guard(inference);
      at::AutoGradMode grad_guard(grad && !inference);
      fn(index, begin, end);
    } catch (...) {
      error = std::current_exception();
    }
    lock.lock();
    errors_[static_cast<size_t>(index)] = error;
    if (--pending_ == 0) done_.notify_one();
  }
}

}  // namespace mvam::core
