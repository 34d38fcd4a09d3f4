// Reconstruction decoder and Cue Gate: shapes, hand-computed losses, the m_eos up-weighting rule.
#include <gtest/gtest.h>

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/memory/recon_decoder.h"
#include "memory_test_util.h"

namespace mvam::memory {
namespace {

using test::max_diff;

TEST(ReconDecoder, ShapesAndTargets) {
  torch::manual_seed(0);
  ReconDecoder recon(ReconOptions().d_clip(6).dim(8).num_heads(2).head_dim(4).ffn_mult(2));
  EXPECT_EQ(recon(torch::randn({2, 3, 8}), torch::randn({2, 5, 6})).sizes(), (std::vector<int64_t>{2, 5, 6}));
  EXPECT_THROW(recon(torch::randn({2, 3, 7}), torch::randn({2, 5, 6})), Error);
  // x = [0, 1, 3, pad] → deltas [1, 2, (pad)], pair mask [1, 1, 0].
  const auto x = torch::tensor({0.f, 1.f, 3.f, 99.f}).view({1, 4, 1});
  const auto t = recon_targets(x, torch::tensor({true, true, true, false}).view({1, 4}));
  EXPECT_TRUE(torch::equal(t.delta.view({-1}).narrow(0, 0, 2), torch::tensor({1.f, 2.f})));
  EXPECT_TRUE(torch::equal(t.mask, torch::tensor({true, true, false}).view({1, 3})));
  EXPECT_TRUE(torch::equal(t.x_prev.view({-1}), torch::tensor({0.f, 1.f, 3.f})));
  EXPECT_THROW(recon_targets(torch::zeros({1, 1, 2}), torch::ones({1, 1}, torch::kBool)), Error);
  // keep_first_recent after truncation: frames 0, 7, 8, 9 — the pair (0, 7) is the gap and is skipped; an evenly
  // subsampled history (0, 3, 6, 9) keeps every pair.
  const auto x4 = torch::arange(4, torch::kFloat).view({1, 4, 1}).repeat({2, 1, 1});
  const auto all = torch::ones({2, 4}, torch::kBool);
  const auto fi = torch::tensor({0, 7, 8, 9, 0, 3, 6, 9}, torch::kLong).view({2, 4});
  EXPECT_TRUE(torch::equal(recon_targets(x4, all, fi).mask,
                           torch::tensor({false, true, true, true, true, true}).view({2, 3})));
  EXPECT_TRUE(torch::equal(recon_targets(x4, all).mask, torch::ones({2, 3}, torch::kBool)));
}

TEST(ReconDecoder, LossOnHandComputedCase) {
  // Pairs: row 0 two valid, row 1 only its second; D = 2.
  const auto pred = torch::tensor({1.f, 0.f, 0.f, 2.f, 5.f, 5.f, 1.f, 1.f}).view({2, 2, 2});
  const auto delta = torch::zeros({2, 2, 2});
  const auto mask = torch::tensor({true, true, false, true}).view({2, 2});
  // ||·||² = 1, 4, (50 masked out), 2 → row 0: (1 + 4) / 2, row 1: 2 / 1; the paper's mean over samples is 2.25
  // (pooling the pairs would give 7/3).
  EXPECT_NEAR(recon_loss(pred, delta, mask).item<double>(), 2.25, 1e-6);
  // A row without a valid pair does not count: row 1 masked out entirely leaves row 0's 2.5.
  EXPECT_NEAR(recon_loss(pred, delta, torch::tensor({true, true, false, false}).view({2, 2})).item<double>(), 2.5, 1e-6);
  // No valid pair (all episodes have M ≤ 1): the loss is 0 and still differentiable.
  const auto p = torch::ones({2, 2, 2}, torch::requires_grad());
  const auto zero = recon_loss(p, delta, torch::zeros({2, 2}, torch::kBool));
  EXPECT_EQ(zero.item<double>(), 0.0);
  zero.backward();
  EXPECT_EQ(p.grad().abs().sum().item<double>(), 0.0);
}

TEST(ReconDecoder, LookAheadLossIsOnePairPerRowThroughTheMeanToken) {
  torch::manual_seed(0);
  ReconDecoder d(ReconOptions().d_clip(6).dim(8).num_heads(2).head_dim(4).ffn_mult(2));
  RecapOutput G{torch::randn({2, 3, 8}), torch::ones({2, 3}, torch::kBool)};
  const auto from = torch::randn({2, 6}), to = torch::randn({2, 6});
  // ||decoder(G, x_t) − (x_{t+K} − x_t)||² per row, then the mean over the rows.
  const auto pred = d(G.tokens, from.unsqueeze(1), G.mask);
  const double want = (pred - (to - from).unsqueeze(1)).pow(2).sum(-1).mean().item<double>();
  EXPECT_NEAR(ahead_loss(*d, G, from, to).item<double>(), want, 1e-5);
  // Frames of P tokens are read through their mean token.
  const auto from3 = from.unsqueeze(1).repeat({1, 3, 1}) + torch::tensor({-1.f, 0.f, 1.f}).view({1, 3, 1});
  const auto to3 = to.unsqueeze(1).repeat({1, 3, 1});
  EXPECT_NEAR(ahead_loss(*d, G, from3, to3).item<double>(), want, 1e-5);
  EXPECT_THROW(ahead_loss(*d, G, from, to3), Error);
}

TEST(CueGate, EosLabels) {
  // Episodes of length 12 and 4 with w_eos = 3: positives on the last 3 frames.
  const auto steps = torch::tensor({0, 8, 9, 11, 0, 1, 3}, torch::kLong);
  const auto len = torch::tensor({12, 12, 12, 12, 4, 4, 4}, torch::kLong);
  EXPECT_TRUE(torch::equal(eos_labels(steps, len, 3), torch::tensor({0.f, 0.f, 1.f, 1.f, 0.f, 1.f, 1.f})));
  EXPECT_THROW(eos_labels(torch::tensor({12}, torch::kLong), torch::tensor({12}, torch::kLong), 3), Error);
  EXPECT_TRUE(torch::equal(eos_weights(torch::tensor({1.f, 0.f}), 5.0), torch::tensor({5.f, 1.f})));
}

TEST(CueGate, LossOnHandComputedCase) {
  // logits 0 and ln 3, labels 1 and 0, m = 5:
  // BCE(0, 1) = ln 2; BCE(ln 3, 0) = −ln(1 − 3/4) = ln 4. Weighted: (5 ln 2 + ln 4) / 6 = 7 ln 2 / 6.
  const auto logits = torch::tensor({0.f, static_cast<float>(std::log(3.0))});
  const auto labels = torch::tensor({1.f, 0.f});
  EXPECT_NEAR(cue_gate_loss(logits, labels, 5.0).item<double>(), 7.0 * std::log(2.0) / 6.0, 1e-6);
  EXPECT_NEAR(cue_gate_loss(logits, labels, 1.0).item<double>(), 3.0 * std::log(2.0) / 2.0, 1e-6);
}

TEST(CueGate, WeightingEqualsResamplingPositives) {
  torch::manual_seed(1);
  const auto logits = torch::randn({9});
  const auto labels = torch::tensor({1.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f});
  // Duplicate every positive m_eos = 5 times and take the plain mean BCE.
  std::vector<at::Tensor> lz, yz;
  for (int64_t i = 0; i < 9; ++i)
    for (int r = 0; r < (labels[i].item<float>() > 0 ? 5 : 1); ++r) {
      lz.push_back(logits[i]);
      yz.push_back(labels[i]);
    }
  const auto plain = torch::binary_cross_entropy_with_logits(torch::stack(lz), torch::stack(yz));
  EXPECT_NEAR(cue_gate_loss(logits, labels, 5.0).item<double>(), plain.item<double>(), 1e-6);
}

TEST(CueGate, ShapesDetachAndMask) {
  torch::manual_seed(2);
  CueGate gate(CueGateOptions().d_vis(10).d_mem(8).d_lang(6).d_gate(4).tau(0.5));
  const auto vis = torch::randn({3, 10}, torch::requires_grad());
  const auto G = torch::randn({3, 5, 8}, torch::requires_grad());
  const auto out = gate(vis, G, torch::randn({3, 6}));
  EXPECT_EQ(out.logits.sizes(), (std::vector<int64_t>{3}));
  EXPECT_LT(max_diff(out.prob, torch::sigmoid(out.logits)), 1e-7);
  EXPECT_TRUE(torch::equal(gate->should_stop(out), out.prob >= 0.5));
  out.logits.sum().backward();
  EXPECT_FALSE(vis.grad().defined());
  EXPECT_GT(G.grad().abs().sum().item<double>(), 0.0);
  // A row without memory behaves as a zero memory vector.
  const auto lang = torch::randn({1, 6});
  const auto v1 = torch::randn({1, 10});
  const auto masked = gate(v1, torch::randn({1, 5, 8}), lang, torch::zeros({1, 5}, torch::kBool));
  const auto zeros = gate(v1, torch::zeros({1, 5, 8}), lang);
  EXPECT_LT(max_diff(masked.logits, zeros.logits), 1e-6);
  EXPECT_THROW(gate(torch::randn({3, 9}), G, torch::randn({3, 6})), Error);
}

}  // namespace
}  // namespace mvam::memory
