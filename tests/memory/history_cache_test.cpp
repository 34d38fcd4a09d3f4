// HistoryCache and batch helpers: overflow policies, padding/truncation, training noise, the shuffled control.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/memory/history_cache.h"
#include "memory_test_util.h"

namespace mvam::memory {
namespace {

using Idx = std::vector<int64_t>;

double max_diff_valid(const HistoryBatch& a, const HistoryBatch& b) {
  return (a.embeddings - b.embeddings).abs().max().item<double>();
}

TEST(HistoryCache, StretchHistoryRepeatsFramesAndEndsOnTheCurrentOne) {
  const at::Tensor x = torch::arange(4, torch::kFloat).unsqueeze(1).repeat({1, 3});  // row i = i
  EXPECT_TRUE(torch::equal(stretch_history(x, 1.0), x));
  const at::Tensor twice = stretch_history(x, 2.0);
  EXPECT_TRUE(torch::equal(twice.select(1, 0), torch::tensor({0, 0, 1, 1, 2, 2, 3, 3}, torch::kFloat)));
  // L = 4, factor 1.5: 6 rows, frame floor(i·4/6) = 0 0 1 2 2 3.
  EXPECT_TRUE(torch::equal(stretch_history(x, 1.5).select(1, 0), torch::tensor({0, 0, 1, 2, 2, 3}, torch::kFloat)));
  EXPECT_EQ(stretch_history(x, 1.1).size(0), 4);  // rounds back to the recorded length
  EXPECT_THROW(stretch_history(x, 0.9), Error);
  EXPECT_THROW(stretch_history(torch::zeros({0, 3}), 2.0), Error);
}

TEST(HistoryCache, SelectFramesPolicies) {
  EXPECT_EQ(select_frames(3, 5, OverflowPolicy::kKeepFirstRecent), (Idx{0, 1, 2}));
  EXPECT_EQ(select_frames(0, 5, OverflowPolicy::kUniform), Idx{});
  EXPECT_EQ(select_frames(10, 4, OverflowPolicy::kKeepFirstRecent), (Idx{0, 7, 8, 9}));
  // round(i·9/3) for i = 0..3.
  EXPECT_EQ(select_frames(10, 4, OverflowPolicy::kUniform), (Idx{0, 3, 6, 9}));
  // round(i·6/4) = 0, 1.5→2, 3, 4.5→5, 6.
  EXPECT_EQ(select_frames(7, 5, OverflowPolicy::kUniform), (Idx{0, 2, 3, 5, 6}));
  EXPECT_THROW(select_frames(5, 1, OverflowPolicy::kUniform), Error);
}

TEST(HistoryCache, KeepFirstRecentPastCap) {
  HistoryCache cache(HistoryOptions().d_clip(4).t_hist(3));
  for (int t = 0; t < 6; ++t) cache.push(torch::full({4}, static_cast<float>(t)));
  EXPECT_EQ(cache.frames_seen(), 6);
  EXPECT_EQ(cache.size(), 3);
  EXPECT_EQ(cache.frame_indices(), (Idx{0, 4, 5}));
  const auto b = cache.batch();
  EXPECT_EQ(b.embeddings.sizes(), (std::vector<int64_t>{1, 3, 1, 4}));
  EXPECT_FLOAT_EQ(b.embeddings[0][1][0][0].item<float>(), 4.0f);
  EXPECT_EQ(b.frame_index[0][2].item<int64_t>(), 5);
  EXPECT_TRUE(b.mask.all().item<bool>());
  cache.clear();
  EXPECT_EQ(cache.size(), 0);
  EXPECT_EQ(cache.frames_seen(), 0);
  EXPECT_THROW(cache.push(torch::zeros({5})), Error);
}

TEST(HistoryCache, UniformPastCap) {
  HistoryCache cache(HistoryOptions().d_clip(2).t_hist(4).overflow(OverflowPolicy::kUniform));
  for (int t = 0; t < 10; ++t) cache.push(torch::full({2}, static_cast<float>(t)));
  EXPECT_EQ(cache.frame_indices(), (Idx{0, 3, 6, 9}));
  EXPECT_FLOAT_EQ(cache.frames()[2][0][0].item<float>(), 6.0f);
}

TEST(HistoryCache, PaddedBatchOfSeveralCaches) {
  HistoryOptions o = HistoryOptions().d_clip(3).t_hist(8).tokens_per_frame(2);
  HistoryCache a(o), b(o), c(o);
  for (int t = 0; t < 3; ++t) a.push(torch::ones({2, 3}) * t);
  b.push(torch::ones({2, 3}) * 9);
  const auto batch = HistoryCache::padded_batch({&a, &b, &c});
  EXPECT_EQ(batch.embeddings.sizes(), (std::vector<int64_t>{3, 3, 2, 3}));
  EXPECT_TRUE(torch::equal(batch.mask, torch::tensor({1, 1, 1, 1, 0, 0, 0, 0, 0}).view({3, 3}).to(torch::kBool)));
  EXPECT_EQ(batch.frame_index[0][2].item<int64_t>(), 2);
  EXPECT_EQ(batch.embeddings[1][1].abs().sum().item<float>(), 0.0f);
  EXPECT_THROW(HistoryCache::padded_batch({&a}, 2), Error);
}

TEST(HistoryCache, PadAndTruncateForTraining) {
  const auto h0 = torch::arange(12, torch::kFloat).view({6, 2});  // 6 frames, D = 2
  const auto h1 = torch::arange(4, torch::kFloat).view({2, 2});   // 2 frames
  const auto batch = pad_histories({h0, h1}, 4, OverflowPolicy::kKeepFirstRecent);
  EXPECT_EQ(batch.embeddings.sizes(), (std::vector<int64_t>{2, 4, 1, 2}));
  EXPECT_TRUE(torch::equal(batch.frame_index[0], torch::tensor({0, 3, 4, 5}, torch::kLong)));
  EXPECT_TRUE(torch::equal(batch.frame_index[1], torch::tensor({0, 1, 0, 0}, torch::kLong)));
  EXPECT_TRUE(torch::equal(batch.mask[1], torch::tensor({1, 1, 0, 0}).to(torch::kBool)));
  EXPECT_FLOAT_EQ(batch.embeddings[0][1][0][1].item<float>(), 7.0f);  // frame 3 = [6, 7]
  EXPECT_EQ(batch.embeddings[1].narrow(0, 2, 2).abs().sum().item<float>(), 0.0f);
}

TEST(HistoryCache, NoiseOnlyOnValidEntries) {
  const auto batch = pad_histories({torch::zeros({300, 8}), torch::zeros({100, 8})}, 300,
                                   OverflowPolicy::kKeepFirstRecent);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(7);
  const auto noisy = add_embedding_noise(batch, 0.1, gen);
  // Padding untouched; the valid noise has the requested standard deviation.
  EXPECT_EQ(noisy.embeddings[1].narrow(0, 100, 200).abs().sum().item<float>(), 0.0f);
  const double sd = noisy.embeddings[0].std().item<double>();
  EXPECT_NEAR(sd, 0.1, 0.005);
  EXPECT_TRUE(torch::equal(add_embedding_noise(batch, 0.0).embeddings, batch.embeddings));
}

TEST(HistoryCache, PerDimensionNoiseHasEachDimensionsStd) {
  const auto batch = pad_histories({torch::zeros({2000, 3}), torch::zeros({10, 3})}, 2000,
                                   OverflowPolicy::kKeepFirstRecent);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(8);
  const auto noisy = add_embedding_noise(batch, torch::tensor({0.0f, 0.01f, 2.0f}), gen);
  const at::Tensor sd = noisy.embeddings[0].reshape({-1, 3}).std(0);
  EXPECT_EQ(sd[0].item<double>(), 0.0);
  EXPECT_NEAR(sd[1].item<double>(), 0.01, 0.0005);
  EXPECT_NEAR(sd[2].item<double>(), 2.0, 0.1);
  EXPECT_EQ(noisy.embeddings[1].narrow(0, 10, 1990).abs().sum().item<float>(), 0.0f);
  EXPECT_THROW(add_embedding_noise(batch, torch::tensor({0.1f, -0.1f, 0.1f})), Error);
  EXPECT_THROW(add_embedding_noise(batch, torch::tensor({0.1f, 0.1f})), Error);
}

TEST(HistoryCache, TrainingHistoryPadsAndNoisesOnlyInTraining) {
  const auto o = HistoryOptions().d_clip(4).t_max(5).sigma_clip(0.5);
  const std::vector<at::Tensor> h{torch::ones({8, 4}), torch::ones({2, 4})};
  const auto eval = training_history(h, o, /*training=*/false);
  EXPECT_EQ(eval.embeddings.sizes(), (std::vector<int64_t>{2, 5, 1, 4}));
  EXPECT_TRUE(torch::equal(eval.frame_index[0], torch::tensor({0, 4, 5, 6, 7}, torch::kLong)));
  EXPECT_EQ(eval.embeddings.sum().item<float>(), 7 * 4.0f);
  const auto train = training_history(h, o, /*training=*/true);
  EXPECT_GT(max_diff_valid(train, eval), 0.0);
  EXPECT_EQ(train.embeddings[1].narrow(0, 2, 3).abs().sum().item<float>(), 0.0f);
}

TEST(HistoryCache, ShufflePermutesValidEntriesOnly) {
  auto batch = pad_histories({torch::arange(5, torch::kFloat).view({5, 1}), torch::arange(3, torch::kFloat).view({3, 1})},
                             6, OverflowPolicy::kKeepFirstRecent);
  batch.embeddings.select(0, 1).narrow(0, 3, 3).fill_(-1.0f);  // mark the padding
  auto gen = at::make_generator<at::CPUGeneratorImpl>(3);
  const auto s = shuffle_history(batch, gen);
  // Same multiset of valid values, frame_index and mask unchanged, padding untouched.
  EXPECT_TRUE(torch::equal(std::get<0>(s.embeddings[0].view({-1}).narrow(0, 0, 5).sort()), torch::arange(5, torch::kFloat)));
  EXPECT_FALSE(torch::equal(s.embeddings, batch.embeddings));
  EXPECT_TRUE(torch::equal(s.frame_index, batch.frame_index));
  EXPECT_TRUE(torch::equal(s.mask, batch.mask));
  EXPECT_TRUE(torch::equal(s.embeddings[1].narrow(0, 3, 3), batch.embeddings[1].narrow(0, 3, 3)));
}

}  // namespace
}  // namespace mvam::memory
