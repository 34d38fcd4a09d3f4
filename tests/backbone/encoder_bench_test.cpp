// The encoder benchmark: the FLOP count by hand for ViT-B/32, and one short run that fills every row.
#include <gtest/gtest.h>

#include "memoryvam/backbone/encoder_bench.h"

namespace bb = mvam::backbone;

TEST(EncoderBench, ViTB32FlopsByHand) {
  // 49 patches × 768 × 3·32·32, then 12 layers at 50 tokens of width 768 (q/k/v 3W, scores and sum, out, MLP 4W),
  // then the 768 → 512 projection; a multiply-add counts 2.
  const int64_t patches = 2LL * 49 * 768 * 3072;
  const int64_t layer = 2LL * 50 * 768 * 2304 + 4LL * 50 * 50 * 768 + 2LL * 50 * 768 * 768 + 4LL * 50 * 768 * 3072;
  EXPECT_EQ(bb::clip_vision_flops(bb::ClipVisionOptions::vit_b32()), patches + 12 * layer + 2LL * 768 * 512);
  EXPECT_EQ(bb::clip_vision_flops(bb::ClipVisionOptions::vit_b32()), 8817623040LL);
}

TEST(EncoderBench, OneRunFillsEveryRow) {
  bb::EncoderBenchOptions o;
  o.batches = {2};
  o.repeats = 1;
  o.frame_size = 64;
  const auto rows = bb::bench_encoders(o);
  ASSERT_EQ(rows.size(), 3u);
  for (const auto& r : rows) {
    EXPECT_EQ(r.batch, 2);
    EXPECT_GT(r.ms_per_call, 0.0) << r.encoder;
    EXPECT_DOUBLE_EQ(r.ms_per_frame, r.ms_per_call / 2) << r.encoder;
    EXPECT_EQ(r.gflops_per_s > 0, r.encoder != "random_conv") << r.encoder;
  }
  o.batches = {0};
  EXPECT_THROW(bb::bench_encoders(o), std::exception);
}
