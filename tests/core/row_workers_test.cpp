#include "memoryvam/core/row_workers.h"

#include <gtest/gtest.h>

#include <atomic>
#include <set>
#include <stdexcept>

#include <ATen/core/grad_mode.h>
#include <c10/core/InferenceMode.h>

#include "memoryvam/core/error.h"

namespace {

using mvam::core::RowWorkers;

TEST(RowWorkers, PartsCoverEveryRowOnceThePartZeroOnTheCaller) {
  RowWorkers w(3);
  EXPECT_EQ(w.threads(), 3);
  for (const int64_t rows : {1, 2, 3, 7, 8, 100}) {
    std::vector<int> seen(static_cast<size_t>(rows), 0);
    std::vector<std::pair<int64_t, int64_t>> ranges(3, {-1, -1});
    std::thread::id part0;
    std::set<std::thread::id> threads;
    std::mutex m;
    w.run(rows, [&](int part, int64_t begin, int64_t end) {
      const std::lock_guard<std::mutex> lock(m);
      for (int64_t r = begin; r < end; ++r) seen[static_cast<size_t>(r)] += 1;
      ranges[static_cast<size_t>(part)] = {begin, end};
      threads.insert(std::this_thread::get_id());
      if (part == 0) part0 = std::this_thread::get_id();
    });
    SCOPED_TRACE(rows);
    EXPECT_EQ(std::count(seen.begin(), seen.end(), 1), rows);
    EXPECT_EQ(part0, std::this_thread::get_id());
    EXPECT_EQ(static_cast<int>(threads.size()), w.parts(rows));
    EXPECT_EQ(w.parts(rows), std::min<int64_t>(3, rows));
    // Contiguous, in order, sizes differing by at most one.
    for (int p = 1; p < w.parts(rows); ++p) EXPECT_EQ(ranges[p].first, ranges[p - 1].second);
    EXPECT_LE(ranges[0].second - ranges[0].first - (ranges[w.parts(rows) - 1].second - ranges[w.parts(rows) - 1].first),
              1);
  }
}

TEST(RowWorkers, WorkersRunUnderTheCallersGradAndInferenceMode) {
  RowWorkers w(2);
  std::atomic<int> inference{0}, grad{0};
  const auto record = [&](int, int64_t, int64_t) {
    inference += c10::InferenceMode::is_enabled();
    grad += at::GradMode::is_enabled();
  };
  {
    c10::InferenceMode mode;
    w.run(2, record);
  }
  EXPECT_EQ(inference.load(), 2);
  EXPECT_EQ(grad.load(), 0);
  inference = 0;
  w.run(2, record);  // plain grad mode
  EXPECT_EQ(inference.load(), 0);
  EXPECT_EQ(grad.load(), 2);
}

TEST(RowWorkers, AnErrorInAnyPartReachesTheCallerAndTheWorkersGoOn) {
  RowWorkers w(2);
  EXPECT_THROW(w.run(4, [](int part, int64_t, int64_t) {
                 if (part == 1) throw std::runtime_error("part 1 failed");
               }),
               std::runtime_error);
  EXPECT_THROW(w.run(4, [](int part, int64_t, int64_t) {
                 if (part == 0) throw std::runtime_error("part 0 failed");
               }),
               std::runtime_error);
  std::atomic<int64_t> rows{0};
  w.run(4, [&](int, int64_t begin, int64_t end) { rows += end - begin; });
  EXPECT_EQ(rows.load(), 4);
}

// Policy copies share their workers: two threads calling run() at once each get every row computed.
TEST(RowWorkers, ConcurrentCallersEachGetEveryRow) {
  RowWorkers w(2);
  const auto caller = [&w](std::atomic<int64_t>& rows, std::atomic<int>& inline_calls) {
    for (int i = 0; i < 200; ++i) {
      std::atomic<int64_t> seen{0};
      const int parts = w.run(10, [&](int, int64_t begin, int64_t end) { seen += end - begin; });
      rows += seen.load();
      if (parts == 1) ++inline_calls;
    }
  };
  std::atomic<int64_t> rows_a{0}, rows_b{0};
  std::atomic<int> inline_a{0}, inline_b{0};
  std::thread a([&] { caller(rows_a, inline_a); }), b([&] { caller(rows_b, inline_b); });
  a.join();
  b.join();
  EXPECT_EQ(rows_a.load(), 2000);
  EXPECT_EQ(rows_b.load(), 2000);
  EXPECT_EQ(w.run(10, [](int, int64_t, int64_t) {}), 2);  // free again: split
}

TEST(RowWorkers, OneThreadComputesInlineAndZeroIsRefused) {
  RowWorkers w(1);
  std::thread::id id;
  EXPECT_EQ(w.run(5, [&](int part, int64_t begin, int64_t end) {
    EXPECT_EQ(part, 0);
    EXPECT_EQ(begin, 0);
    EXPECT_EQ(end, 5);
    id = std::this_thread::get_id();
  }), 1);
  EXPECT_EQ(id, std::this_thread::get_id());
  EXPECT_THROW(RowWorkers(0), mvam::Error);
  EXPECT_GE(mvam::core::default_row_threads(), 1);
}

}  // namespace
