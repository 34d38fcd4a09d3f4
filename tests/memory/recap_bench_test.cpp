// The Recap benchmark: its FLOP model against the products the compressor actually runs (core/op_census.h), and
// its rows.
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/op_census.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/memory/recap_bench.h"
#include "memoryvam/memory/recap_compressor.h"

namespace mvam::memory {
namespace {

TEST(RecapBench, FlopModelEqualsTheProductsEachModeRuns) {
  for (const auto& [preset, change_sum] : std::vector<std::pair<std::string, bool>>{
           {"tiny", false}, {"small", false}, {"small", true}}) {
    core::Config cfg = core::Config::load_preset(preset);
    if (change_sum) cfg.set("recap.change_sum=true");
    const MemoryConfig mc = MemoryConfig::from(cfg);
    const RecapOptions& o = mc.recap;
    RecapCompressor recap(o);
    recap->eval();
    c10::InferenceMode inference;
    const int64_t P = o.tokens_per_frame(), D = o.d_clip();
    for (const int64_t T : {1, 2, 7}) {
      SCOPED_TRACE(preset + (change_sum ? " with the change sum" : "") + ", T = " + std::to_string(T));
      const at::Tensor frames = torch::randn({1, T, P, D});
      const HistoryBatch h{frames, torch::ones({1, T}, torch::kBool), torch::arange(T).unsqueeze(0)};
      EXPECT_DOUBLE_EQ(core::count_flops([&] { recap(h); }), static_cast<double>(recap_step_flops(o, T, false)));
      // Streaming: T − 1 frames held, then the step that appends the T-th and reads the memory.
      StreamingRecap s(recap, T + 1);
      for (int64_t t = 0; t + 1 < T; ++t) s.append(frames.select(1, t));
      s.memory();
      const double step = core::count_flops([&] {
        s.append(frames.select(1, T - 1));
        s.memory();
      });
      EXPECT_DOUBLE_EQ(step, static_cast<double>(recap_step_flops(o, T, true)));
    }
  }
}

TEST(RecapBench, RowsPerHistoryLengthWithOperatorsThatDoNotGrowWithTheHistory) {
  const MemoryConfig mc = MemoryConfig::from(core::Config::load_preset("tiny"));
  RecapBenchOptions bo;
  bo.history_lengths = {1, 8, 32};
  bo.repeats = 2;
  const auto rows = bench_recap(mc, bo);
  ASSERT_EQ(rows.size(), 3u);
  for (const auto& r : rows) {
    EXPECT_GT(r.full_ms, 0);
    EXPECT_GT(r.stream_ms, 0);
    EXPECT_GT(r.stream_ops, 0);
    EXPECT_EQ(r.stream_flops, recap_step_flops(mc.recap, r.history, true));
  }
  // Every held frame is one more row of the same operators, not more operators.
  EXPECT_EQ(rows[1].full_ops, rows[2].full_ops);
  EXPECT_EQ(rows[1].stream_ops, rows[2].stream_ops);
  bo.repeats = 0;
  EXPECT_THROW(bench_recap(mc, bo), Error);
}

}  // namespace
}  // namespace mvam::memory
