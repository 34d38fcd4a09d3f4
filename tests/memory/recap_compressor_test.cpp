// RecapCompressor and StreamingRecap: shapes, mask semantics, order sensitivity, gradients, streaming = batch.
#include <cmath>

#include <gtest/gtest.h>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/memory/recap_compressor.h"
#include "memoryvam/memory/recon_decoder.h"
#include "memoryvam/nn/packed_linear.h"
#include "memory_test_util.h"

namespace mvam::memory {
namespace {

using test::max_diff;
using test::small_recap;

HistoryBatch random_batch(int64_t B, int64_t T, int64_t P, int64_t D, std::vector<int64_t> lengths) {
  std::vector<at::Tensor> h;
  for (int64_t n : lengths) h.push_back(torch::randn({n, P, D}));
  return pad_histories(h, T, OverflowPolicy::kKeepFirstRecent);
}

TEST(RecapCompressor, Shapes) {
  torch::manual_seed(0);
  RecapCompressor recap(small_recap(/*tokens_per_frame=*/3));
  const auto batch = random_batch(2, 5, 3, 16, {5, 2});
  const auto out = recap(batch);
  EXPECT_EQ(out.tokens.sizes(), (std::vector<int64_t>{2, 4, 32}));
  EXPECT_EQ(out.mask.sizes(), (std::vector<int64_t>{2, 4}));
  EXPECT_TRUE(out.mask.all().item<bool>());
  // [B, T, D] is accepted when P = 1; a wrong width is rejected with a named error.
  RecapCompressor one(small_recap());
  HistoryBatch flat = random_batch(2, 4, 1, 16, {4, 4});
  flat.embeddings = flat.embeddings.squeeze(2);
  EXPECT_EQ(one(flat).tokens.sizes(), (std::vector<int64_t>{2, 4, 32}));
  flat.embeddings = torch::randn({2, 4, 15});
  EXPECT_THROW(one(flat), Error);
}

TEST(RecapCompressor, EmptyHistoryGivesFalseMask) {
  torch::manual_seed(0);
  RecapCompressor recap(small_recap());
  const auto out = recap(random_batch(2, 3, 1, 16, {0, 3}));
  EXPECT_FALSE(out.mask[0].any().item<bool>());
  EXPECT_TRUE(out.mask[1].all().item<bool>());
  EXPECT_TRUE(torch::isfinite(out.tokens).all().item<bool>());
  const auto none = RecapOutput::none(3, 4, 32);
  EXPECT_EQ(none.tokens.sizes(), (std::vector<int64_t>{3, 4, 32}));
  EXPECT_FALSE(none.mask.any().item<bool>());
}

TEST(RecapCompressor, PaddedEntriesNeverInfluenceG) {
  torch::manual_seed(1);
  RecapCompressor recap(small_recap(2));
  auto batch = random_batch(2, 6, 2, 16, {6, 3});
  const auto g0 = recap(batch).tokens;
  // Garbage (even NaN) and other frame indices in the padding change nothing.
  HistoryBatch changed = batch;
  changed.embeddings = batch.embeddings.clone();
  changed.embeddings[1].narrow(0, 3, 3).fill_(1e4);
  changed.embeddings[1][5][1][0] = std::numeric_limits<float>::quiet_NaN();
  changed.frame_index = batch.frame_index.clone();
  changed.frame_index[1].narrow(0, 3, 3).fill_(42);
  const auto g1 = recap(changed).tokens;
  EXPECT_EQ(max_diff(g0, g1), 0.0);
  // A padded batch equals the same rows without padding.
  HistoryBatch row1{batch.embeddings.narrow(0, 1, 1).narrow(1, 0, 3), batch.mask.narrow(0, 1, 1).narrow(1, 0, 3),
                    batch.frame_index.narrow(0, 1, 1).narrow(1, 0, 3)};
  EXPECT_LT(max_diff(recap(row1).tokens[0], g0[1]), 1e-5);
  // Changing one valid entry changes G of its row only.
  HistoryBatch valid = batch;
  valid.embeddings = batch.embeddings.clone();
  valid.embeddings[1][2] += 0.5;
  const auto g2 = recap(valid).tokens;
  EXPECT_GT(max_diff(g2[1], g0[1]), 1e-4);
  EXPECT_EQ(max_diff(g2[0], g0[0]), 0.0);
}

TEST(RecapCompressor, OrderSensitivityComesFromTemporalEncoding) {
  torch::manual_seed(2);
  RecapCompressor recap(small_recap());
  const auto batch = random_batch(1, 8, 1, 16, {8});
  HistoryBatch reversed = batch;
  reversed.embeddings = batch.embeddings.flip({1});
  // Same frames in another order: G changes.
  EXPECT_GT(max_diff(recap(batch).tokens, recap(reversed).tokens), 1e-3);
  // With every frame at the same temporal position the resampler is permutation invariant.
  HistoryBatch same = batch, same_rev = reversed;
  same.frame_index = torch::zeros_like(batch.frame_index);
  same_rev.frame_index = same.frame_index;
  EXPECT_LT(max_diff(recap(same).tokens, recap(same_rev).tokens), 1e-5);
  // The shuffled-memory control changes G too, and leaves the empty/valid masks alone.
  auto opts = small_recap();
  RecapCompressor shuffled(opts.shuffle_history(true));
  torch::NoGradGuard ng;
  for (size_t i = 0; i < recap->parameters().size(); ++i) shuffled->parameters()[i].copy_(recap->parameters()[i]);
  const at::Tensor g = shuffled(batch).tokens;
  EXPECT_GT(max_diff(g, recap(batch).tokens), 1e-3);
  // Its permutation does not follow the global RNG: the same history gives the same G on every run.
  torch::manual_seed(5);
  EXPECT_TRUE(torch::equal(shuffled(batch).tokens, g));
}

TEST(RecapCompressor, LearnedTemporalEncoding) {
  torch::manual_seed(3);
  RecapCompressor recap(small_recap().temporal_pe("learned").t_hist(10));
  EXPECT_EQ(recap->temporal_pe.sizes(), (std::vector<int64_t>{10, 32}));
  auto batch = random_batch(1, 4, 1, 16, {4});
  EXPECT_EQ(recap(batch).tokens.sizes(), (std::vector<int64_t>{1, 4, 32}));
  batch.frame_index[0][3] = 10;
  EXPECT_THROW(recap(batch), Error);
}

TEST(RecapCompressor, GradientReachesEveryParameter) {
  torch::manual_seed(4);
  const auto ro = small_recap(2);
  RecapCompressor recap(ro);
  ReconDecoder recon(ReconOptions().d_clip(16).dim(32).num_heads(2).head_dim(8).ffn_mult(2));
  CueGate gate(CueGateOptions().d_vis(8).d_mem(32).d_lang(6).d_gate(8));
  const auto batch = random_batch(2, 5, 2, 16, {5, 3});
  const auto out = recap(batch);
  const auto tg = recon_targets(batch.embeddings, batch.mask);
  const auto pred = recon(out.tokens, tg.x_prev, out.mask);
  const auto vis = torch::randn({2, 8}, torch::requires_grad());
  const auto q = gate(vis, out.tokens, torch::randn({2, 6}), out.mask);
  const auto loss = recon_loss(pred, tg.delta, tg.mask) + cue_gate_loss(q.logits, torch::tensor({1.0f, 0.0f}), 5.0);
  loss.backward();
  for (auto* m : std::vector<torch::nn::Module*>{recap.get(), recon.get(), gate.get()})
    for (const auto& p : m->named_parameters()) {
      ASSERT_TRUE(p.value().grad().defined()) << m->name() << " " << p.key();
      EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << m->name() << " " << p.key();
    }
  // The gate's visual input is detached: no gradient flows back to the backbone features.
  EXPECT_FALSE(vis.grad().defined());
}

// standardize_input: the compressor with statistics (μ, σ) on x is the plain compressor on (x − μ) / σ, in the
// batch and the streaming path; the statistics are buffers, so they travel in checkpoints.
TEST(RecapCompressor, StandardizedInputIsThePlainCompressorOnStandardizedEmbeddings) {
  torch::manual_seed(3);
  RecapCompressor plain(small_recap());
  RecapCompressor standard(small_recap().standardize_input(true));
  {
    torch::NoGradGuard ng;
    auto src = plain->named_parameters();
    for (auto& p : standard->named_parameters()) p.value().copy_(src[p.key()]);
  }
  // Identity until statistics are set.
  auto batch = random_batch(2, 6, 1, 16, {6, 4});
  EXPECT_LT(max_diff(standard(batch).tokens, plain(batch).tokens), 1e-6);
  const at::Tensor mean = torch::randn({16}) * 5, std = torch::rand({16}) * 0.1 + 0.01;
  standard->set_input_stats(mean, std);
  HistoryBatch raw = batch;
  raw.embeddings = batch.embeddings * std + mean;
  EXPECT_LT(max_diff(standard(raw).tokens, plain(batch).tokens), 1e-4);
  EXPECT_LT(max_diff(standard->standardize(raw.embeddings.select(1, 0)), batch.embeddings.select(1, 0)), 1e-4);
  // Streaming reads raw frames too.
  standard->eval();
  StreamingRecap stream(standard, 64);
  for (int64_t t = 0; t < 4; ++t) stream.append(raw.embeddings.select(1, t).squeeze(1));
  HistoryBatch first4 = raw;
  first4.embeddings = raw.embeddings.narrow(1, 0, 4);
  first4.mask = raw.mask.narrow(1, 0, 4);
  first4.frame_index = raw.frame_index.narrow(1, 0, 4);
  torch::NoGradGuard ng;
  EXPECT_LT(max_diff(stream.memory().tokens, standard(first4).tokens), 1e-5);
  // Buffers, not parameters: nothing for an optimizer, but saved with the weights.
  EXPECT_EQ(standard->named_parameters().size(), plain->named_parameters().size());
  EXPECT_TRUE(torch::equal(standard->named_buffers()["input_std"], std));
  EXPECT_EQ(plain->named_buffers().size(), 0u);
}

TEST(RecapCompressor, InputStatisticsAreValidated) {
  RecapCompressor plain(small_recap());
  EXPECT_THROW(plain->set_input_stats(torch::zeros({16}), torch::ones({16})), Error);
  EXPECT_TRUE(torch::equal(plain->standardize(torch::ones({2, 16})), torch::ones({2, 16})));
  RecapCompressor standard(small_recap().standardize_input(true));
  EXPECT_THROW(standard->set_input_stats(torch::zeros({15}), torch::ones({15})), Error);
  EXPECT_THROW(standard->set_input_stats(torch::zeros({16}), torch::zeros({16})), Error);
  auto nan_mean = torch::zeros({16});
  nan_mean[3] = NAN;
  EXPECT_THROW(standard->set_input_stats(nan_mean, torch::ones({16})), Error);
  EXPECT_THROW(standard->standardize(torch::ones({2, 15})), Error);
}

TEST(RecapCompressor, TrainingNoiseCountsInStandardizedUnits) {
  RecapCompressor standard(small_recap().standardize_input(true));
  const at::Tensor std = torch::full({16}, 0.02);
  standard->set_input_stats(torch::zeros({16}), std);
  const auto batch = random_batch(1, 500, 1, 16, {500});
  // σ_clip = 0.1 on values whose spread is 0.02: raw noise 0.002 per dimension, 0.1 after standardising.
  const at::Tensor noise = standard->add_noise(batch, 0.1).embeddings - batch.embeddings;
  EXPECT_NEAR(noise.std().item<double>(), 0.002, 2e-4);
  EXPECT_NEAR(standard->standardize(noise).std().item<double>(), 0.1, 0.01);
  RecapCompressor plain(small_recap());
  EXPECT_NEAR((plain->add_noise(batch, 0.1).embeddings - batch.embeddings).std().item<double>(), 0.1, 0.01);
}

// recap.change_sum: c is 0.25 · Σ over consecutive valid frames of mean_p ReLU(W (x̃_j − x̃_{j−1})), computed
// here frame by frame; a still scene adds nothing, a repeated change adds its term once per repeat, and a fresh
// compressor gives the paper's G (change_out starts at zero).
TEST(RecapCompressor, ChangeSumIsTheSumOfFrameChanges) {
  torch::manual_seed(7);
  RecapCompressor summing(small_recap(2).change_sum(true));
  const auto batch = random_batch(2, 6, 2, 16, {6, 3});
  torch::NoGradGuard ng;
  const at::Tensor c = summing->change_summary(batch);
  ASSERT_EQ(c.sizes(), (std::vector<int64_t>{2, 32}));
  const at::Tensor W = summing->change_proj->weight;  // [d, D_clip]
  for (int64_t b = 0; b < 2; ++b) {
    at::Tensor want = torch::zeros({32});
    const int64_t n = batch.mask[b].sum().item<int64_t>();
    for (int64_t j = 1; j < n; ++j)
      for (int64_t p = 0; p < 2; ++p)
        want += 0.25 / 2 * torch::relu(W.matmul(batch.embeddings[b][j][p] - batch.embeddings[b][j - 1][p]));
    EXPECT_LT(max_diff(c[b], want), 1e-5) << "row " << b;
  }
  // A still scene of any length sums to zero; a change made three times sums to three times its term.
  const at::Tensor a = torch::randn({2, 16}), d = torch::randn({2, 16});
  const at::Tensor still = pad_histories({a.unsqueeze(0).expand({5, 2, 16})}, 5, OverflowPolicy::kKeepFirstRecent)
                               .embeddings;
  EXPECT_EQ(summing->change_summary({still, torch::ones({1, 5}, torch::kBool), torch::zeros({1, 5}, torch::kLong)})
                .abs().max().item<double>(), 0.0);
  auto rises = [&](int64_t times) {
    std::vector<at::Tensor> frames;
    for (int64_t i = 0; i < times; ++i) frames.insert(frames.end(), {a, a + d.abs(), a + d.abs()});
    return summing->change_summary(pad_histories({torch::stack(frames)}, 3 * times, OverflowPolicy::kKeepFirstRecent));
  };
  const at::Tensor up = 0.25 * torch::relu(nn::linear(summing->change_proj, d.abs())).mean(0);
  const at::Tensor down = 0.25 * torch::relu(nn::linear(summing->change_proj, -d.abs())).mean(0);
  EXPECT_LT(max_diff(rises(3)[0], 3 * up + 2 * down), 1e-5);
  // Fresh, it is the paper's compressor: the same G as one without the sum, given the same shared weights.
  RecapCompressor plain(small_recap(2));
  for (const auto& kv : plain->named_parameters()) kv.value().copy_(summing->named_parameters()[kv.key()]);
  EXPECT_LT(max_diff(summing(batch).tokens, plain(batch).tokens), 1e-6);
  // Trained, the sum reaches G; padding still never does; without change_sum there is no summary to ask for.
  summing->change_out->weight.normal_();
  EXPECT_GT(max_diff(summing(batch).tokens, plain(batch).tokens), 1e-3);
  HistoryBatch garbage = batch;
  garbage.embeddings = batch.embeddings.clone();
  garbage.embeddings[1].narrow(0, 3, 3).fill_(1e4);
  EXPECT_EQ(max_diff(summing(garbage).tokens, summing(batch).tokens), 0.0);
  EXPECT_THROW(plain->change_summary(batch), Error);
}

TEST(RecapCompressor, GradientReachesTheChangeSum) {
  torch::manual_seed(8);
  RecapCompressor recap(small_recap().change_sum(true));
  {
    torch::NoGradGuard ng;
    recap->change_out->weight.normal_(0, 0.1);  // as after a first step (it starts at zero)
  }
  recap(random_batch(2, 5, 1, 16, {5, 3})).tokens.square().sum().backward();
  for (const auto& p : recap->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
  }
}

// Streaming appends, compared with the batch computation on the same kept frames.
// With `reuse_buffer` the caller writes every frame into one tensor it overwrites in place, as a control loop that
// reuses its frame buffer does: the stream must keep what it needs, not views of the caller's tensor.
void check_streaming(int64_t P, int64_t t_hist, int64_t steps, std::vector<int64_t> check_at,
                     bool change_sum = false, bool reuse_buffer = false) {
  torch::manual_seed(10 + P);
  RecapCompressor recap(small_recap(P).change_sum(change_sum));
  recap->eval();
  if (change_sum) {
    torch::NoGradGuard ng;
    recap->change_out->weight.normal_();
  }
  StreamingRecap stream(recap, t_hist);
  HistoryCache cache(HistoryOptions().d_clip(16).tokens_per_frame(P).t_hist(t_hist));
  const int64_t B = 2;
  std::vector<HistoryCache> caches(B, cache);
  at::Tensor buffer = torch::empty({B, P, 16});
  for (int64_t t = 0; t < steps; ++t) {
    const auto x = torch::randn({B, P, 16});
    const at::Tensor given = reuse_buffer ? buffer.copy_(x) : x;
    stream.append(P == 1 ? given.squeeze(1) : given);
    for (int64_t b = 0; b < B; ++b) caches[b].push(x[b]);
    if (std::find(check_at.begin(), check_at.end(), t + 1) == check_at.end()) continue;
    const auto s = stream.memory();
    torch::NoGradGuard ng;
    const auto full = recap(HistoryCache::padded_batch({&caches[0], &caches[1]}));
    const double diff = max_diff(s.tokens, full.tokens);
    EXPECT_LT(diff, 1e-5) << "P=" << P << " length " << t + 1;
    EXPECT_TRUE(s.mask.all().item<bool>());
    EXPECT_EQ(stream.size(), std::min(t + 1, t_hist));
    // The streaming history is the cache's kept frames.
    EXPECT_TRUE(torch::equal(stream.history().frame_index[0], torch::tensor(caches[0].frame_indices(), torch::kLong)));
  }
}

TEST(StreamingRecap, EqualsBatchAtSeveralLengths) { check_streaming(1, 64, 40, {1, 2, 7, 23, 40}); }
TEST(StreamingRecap, EqualsBatchWithSeveralTokensPerFrame) { check_streaming(3, 64, 12, {1, 5, 12}); }
TEST(StreamingRecap, EqualsBatchPastTheCap) { check_streaming(1, 6, 20, {5, 6, 7, 11, 12, 20}); }
TEST(StreamingRecap, EqualsBatchWithTheChangeSum) {
  check_streaming(1, 64, 40, {1, 2, 7, 40}, true);
  check_streaming(3, 64, 12, {1, 5, 12}, true);
  check_streaming(1, 6, 20, {5, 6, 7, 12, 20}, true);
}
TEST(StreamingRecap, EqualsBatchWhenTheCallerReusesItsFrameBuffer) {
  check_streaming(1, 64, 12, {1, 2, 7, 12}, true, true);
  check_streaming(3, 6, 12, {5, 6, 7, 12}, true, true);
}

// The streaming step projects the learned queries through the first block once per episode: the same numbers as
// projecting them every step, and reset() picks up weights changed in between.
TEST(StreamingRecap, TheFirstBlocksQueryProjectionIsComputedOncePerEpisodeAndExactly) {
  torch::manual_seed(12);
  RecapCompressor recap(small_recap());
  recap->eval();
  torch::NoGradGuard ng;
  const at::Tensor media = torch::randn({2, 9, 32});
  std::vector<nn::KeyValue> kv;
  for (const auto& layer : *recap->layers) kv.push_back(layer->as<PerceiverBlockImpl>()->media_kv(media));
  const LatentProjection first = recap->first_projection(2);
  EXPECT_TRUE(torch::equal(recap->resample(kv, at::Tensor(), 2, &first), recap->resample(kv, at::Tensor(), 2)));

  StreamingRecap stream(recap, 16);
  const at::Tensor frames = torch::randn({5, 2, 16});
  for (int64_t t = 0; t < 5; ++t) stream.append(frames[t]);
  const at::Tensor before = stream.memory().tokens;
  recap->latents.add_(torch::randn_like(recap->latents));  // new learned queries: a different first projection
  stream.reset();
  for (int64_t t = 0; t < 5; ++t) stream.append(frames[t]);
  const at::Tensor after = stream.memory().tokens;
  EXPECT_GT(max_diff(before, after), 1e-3);
  EXPECT_LT(max_diff(after, recap(stream.history()).tokens), 1e-5);
}

TEST(StreamingRecap, ResetAndEmpty) {
  torch::manual_seed(6);
  RecapCompressor recap(small_recap());
  StreamingRecap stream(recap, 8);
  EXPECT_FALSE(stream.memory().mask.any().item<bool>());
  stream.append(torch::randn({3, 16}));
  EXPECT_EQ(stream.memory().tokens.sizes(), (std::vector<int64_t>{3, 4, 32}));
  EXPECT_THROW(stream.append(torch::randn({2, 16})), Error);
  stream.reset();
  EXPECT_EQ(stream.frames_seen(), 0);
  stream.append(torch::randn({2, 16}));
  EXPECT_EQ(stream.size(), 1);
  // Uniform overflow cannot be streamed past the cap.
  StreamingRecap uniform(recap, 2, OverflowPolicy::kUniform);
  uniform.append(torch::randn({1, 16}));
  uniform.append(torch::randn({1, 16}));
  EXPECT_THROW(uniform.append(torch::randn({1, 16})), Error);
}

}  // namespace
}  // namespace mvam::memory
