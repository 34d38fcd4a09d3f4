// core::BatchShard: without a shard the draws are the plain ones; N shards together draw the global batch.
#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"

namespace mvam::core {
namespace {

at::Generator gen(uint64_t seed) { return at::detail::createCPUGenerator(seed); }

TEST(BatchShard, WithoutAShardTheDrawsAndNormalisersAreThePlainOnes) {
  EXPECT_EQ(current_batch_shard().count, 1);
  EXPECT_TRUE(at::equal(shard_randn({3, 5}, gen(7), at::kFloat), at::randn({3, 5}, gen(7), at::kFloat)));
  EXPECT_TRUE(at::equal(shard_rand({4}, gen(7), at::kDouble), at::rand({4}, gen(7), at::kDouble)));
  const at::Tensor w = at::tensor({2.5f});
  EXPECT_TRUE(shard_normaliser(w).is_same(w));
}

TEST(BatchShard, TheShardsRowsTogetherAreTheGlobalBatchsDraw) {
  // Two ranks of 3 rows draw exactly the 6 rows one process draws, and leave the generator where it leaves it.
  const at::Tensor global = at::randn({6, 4, 2}, gen(11), at::kFloat);
  std::vector<at::Tensor> rows;
  for (int64_t k = 0; k < 2; ++k) {
    BatchShardGuard guard({k, 2, [](const at::Tensor& t) { return t * 2; }});
    at::Generator g = gen(11);
    rows.push_back(shard_randn({3, 4, 2}, g, at::kFloat));
    EXPECT_TRUE(at::equal(at::randn({2}, g, at::kFloat), [] {
      at::Generator ref = gen(11);
      (void)at::randn({6, 4, 2}, ref, at::kFloat);
      return at::randn({2}, ref, at::kFloat);
    }()));
  }
  EXPECT_TRUE(at::equal(at::cat(rows), global));
  EXPECT_EQ(current_batch_shard().count, 1);  // the guards put the plain shard back
}

TEST(BatchShard, DrawsForAGpuComeFromTheCpuGeneratorAndMatchTheCpuDraw) {
  if (!at::hasCUDA()) GTEST_SKIP() << "no CUDA device here: the GPU half runs under scripts/gpu_check.sh";
  const at::Tensor on_gpu = shard_randn({3, 5}, gen(7), at::TensorOptions().dtype(at::kFloat).device(at::kCUDA));
  EXPECT_TRUE(on_gpu.is_cuda());
  EXPECT_TRUE(at::equal(on_gpu.cpu(), at::randn({3, 5}, gen(7), at::kFloat)));
  // Without a generator: the default CPU generator, which a checkpoint saves, advances; no CUDA generator does.
  at::manual_seed(3);
  const at::Tensor a = shard_rand({4}, c10::nullopt, at::TensorOptions().device(at::kCUDA));
  at::manual_seed(3);
  EXPECT_TRUE(at::equal(a.cpu(), at::rand({4})));
}

TEST(BatchShard, TheNormaliserIsTheGlobalOneOverTheShardCount) {
  // With sum_over_shards standing in for an all-reduce of two ranks that hold 3 and 5: (3 + 5) / 2 on each.
  BatchShardGuard guard({0, 2, [](const at::Tensor& t) { return t + 5.0; }});
  EXPECT_DOUBLE_EQ(shard_normaliser(at::tensor({3.0})).item<double>(), 4.0);
}

TEST(BatchShard, AnIndexOutsideTheCountOrAMissingSumIsRefused) {
  EXPECT_THROW(BatchShardGuard({2, 2, [](const at::Tensor& t) { return t; }}), Error);
  EXPECT_THROW(BatchShardGuard({0, 2, nullptr}), Error);
  EXPECT_THROW(BatchShardGuard({0, 0, nullptr}), Error);
}

}  // namespace
}  // namespace mvam::core
