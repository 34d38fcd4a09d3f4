#include <gtest/gtest.h>

#include <cmath>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/diffusion/edm.h"
#include "memoryvam/diffusion/sampling.h"
#include "memoryvam/policy/diffusion_action_head.h"
#include "support/fixture.h"
#include "support/randomise.h"

using namespace mvam;
using namespace mvam::policy;

namespace {

using mvam::test::randomise;

DiffusionActionHeadOptions tiny_head_options(bool use_memory = true) {
  return DiffusionActionHeadOptions()
      .obs_dim(12).mem_dim(10).lang_dim(6).proprio_dim(3).max_obs_tokens(8).max_mem_tokens(4).use_memory(use_memory)
      .action_dim(7).horizon(8).dim(32).num_enc_layers(1).num_dec_layers(1).num_heads(2).head_dim(16).ffn_mult(2);
}

ActionCondition random_head_condition(int64_t B, uint64_t seed = 3) {
  torch::manual_seed(seed);
  return {torch::randn({B, 6}), torch::randn({B, 8, 12}), torch::randn({B, 4, 10}), torch::ones({B, 4}, torch::kBool),
          torch::randn({B, 3})};
}

}  // namespace

TEST(EdmPreconditioning, CoefficientsMatchHandComputedValues) {
  // σ_d = 0.5: σ = 0.5 → c_skip = 0.25/0.5, c_out = 0.25/√0.5, c_in = 1/√0.5, c_noise = ln(0.5)/4;
  //            σ = 2   → c_skip = 0.25/4.25, c_out = 1/√4.25, c_in = 1/√4.25, c_noise = ln(2)/4.
  const auto c = diffusion::EdmPreconditioning(0.5).coefficients(torch::tensor({0.5f, 2.0f}));
  EXPECT_TRUE(test::all_close(c.skip, torch::tensor({0.5f, 0.0588235f}), 1e-6));
  EXPECT_TRUE(test::all_close(c.out, torch::tensor({0.3535534f, 0.4850713f}), 1e-6));
  EXPECT_TRUE(test::all_close(c.in, torch::tensor({1.4142136f, 0.4850713f}), 1e-6));
  EXPECT_TRUE(test::all_close(c.noise, torch::tensor({-0.1732868f, 0.1732868f}), 1e-6));
}

TEST(DiffusionActionHead, DenoiserAppliesEdmPreconditioning) {
  DiffusionActionHead head(tiny_head_options());
  randomise(*head, 11);
  torch::NoGradGuard no_grad;
  const ActionCondition cond = random_head_condition(2);
  const EncodedContext ctx = head->encode(cond);
  const at::Tensor x = torch::randn({2, 8, 7});
  // σ = 0.5 and σ = 2 for the two rows (hand-computed coefficients as above).
  const at::Tensor d = head->denoise(x, torch::tensor({0.5f, 2.0f}), ctx);
  const at::Tensor c_in = torch::tensor({1.4142136f, 0.4850713f}).view({2, 1, 1});
  const at::Tensor f = head->network(x * c_in, torch::tensor({-0.1732868f, 0.1732868f}), ctx);
  const at::Tensor expect = torch::tensor({0.5f, 0.0588235f}).view({2, 1, 1}) * x +
                            torch::tensor({0.3535534f, 0.4850713f}).view({2, 1, 1}) * f;
  EXPECT_TRUE(test::all_close(d, expect, 1e-5));
}

TEST(DiffusionActionHead, ExponentialScheduleAndDdimStepMatchHandValues) {
  // σ_i = 80·(0.001/80)^(i/9), i = 0..9, then 0.
  const at::Tensor s = diffusion::exponential_sigmas(10, 0.001, 80.0);
  ASSERT_EQ(s.size(0), 11);
  for (int i = 0; i < 10; ++i)
    EXPECT_NEAR(s[i].item<double>(), 80.0 * std::pow(0.001 / 80.0, i / 9.0), 1e-5 * 80.0 * std::pow(0.001 / 80.0, i / 9.0));
  EXPECT_EQ(s[10].item<double>(), 0.0);
  // x' = (σ'/σ)·x + (1 − σ'/σ)·D: x = 2, D = 1, σ = 1, σ' = 0.5 → 1.5; σ' = 0 → D.
  EXPECT_NEAR(diffusion::ddim_step(torch::tensor({2.0f}), torch::tensor({1.0f}), 1.0, 0.5).item<double>(), 1.5, 1e-7);
  EXPECT_NEAR(diffusion::ddim_step(torch::tensor({2.0f}), torch::tensor({1.0f}), 1.0, 0.0).item<double>(), 1.0, 1e-7);
}

TEST(DiffusionActionHead, SamplerMatchesClosedFormWhenTheNetworkOutputsZero) {
  // With F ≡ 0 the denoiser is D(x; σ) = c_skip(σ)·x, so 10 DDIM steps multiply the start x_0 = 80·ε by
  // Π_i [r_i + (1 − r_i)·c_skip(σ_i)], r_i = σ_{i+1}/σ_i (r_9 = 0).
  DiffusionActionHead head(tiny_head_options());
  {
    torch::NoGradGuard no_grad;
    head->action_out->weight.zero_();
    head->action_out->bias.zero_();
  }
  const at::Tensor noise = torch::randn({2, 8, 7});
  torch::NoGradGuard no_grad;
  const at::Tensor a = head->sample_from(random_head_condition(2), noise);
  double factor = 80.0;
  for (int i = 0; i < 10; ++i) {
    const double si = 80.0 * std::pow(0.001 / 80.0, i / 9.0);
    const double sn = i < 9 ? 80.0 * std::pow(0.001 / 80.0, (i + 1) / 9.0) : 0.0;
    const double r = sn / si, c_skip = 0.25 / (si * si + 0.25);
    factor *= r + (1 - r) * c_skip;
  }
  EXPECT_TRUE(test::all_close(a, noise * factor, 1e-6, 1e-4));
}

TEST(DiffusionActionHead, SamplerIsDeterministicForASeed) {
  DiffusionActionHead head(tiny_head_options());
  randomise(*head, 5);
  torch::NoGradGuard no_grad;
  const ActionCondition cond = random_head_condition(3);
  const at::Tensor a = head->sample(cond, 42), b = head->sample(cond, 42), c = head->sample(cond, 43);
  EXPECT_EQ(a.sizes(), (std::vector<int64_t>{3, 8, 7}));
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_GT(test::max_abs_diff(a, c), 1e-3);
}

TEST(DiffusionActionHead, PathwayTwoOffMakesTheHeadIndependentOfMemory) {
  torch::NoGradGuard no_grad;
  ActionCondition c1 = random_head_condition(2, 1), c2 = c1;
  c2.memory = torch::randn({2, 4, 10}) * 5;  // different G, everything else equal
  // Pathway 2 off: no parameter reads G, the output is bit-identical.
  DiffusionActionHead off(tiny_head_options(/*use_memory=*/false));
  randomise(*off, 7);
  EXPECT_TRUE(torch::equal(off->sample(c1, 9), off->sample(c2, 9)));
  c2.memory = torch::Tensor();  // not even needed
  EXPECT_TRUE(torch::equal(off->sample(c1, 9), off->sample(c2, 9)));
  for (const auto& kv : off->named_parameters()) EXPECT_EQ(kv.key().find("mem"), std::string::npos) << kv.key();
  // Pathway 2 on (positive control): G changes the actions; a fully masked G does not.
  DiffusionActionHead on(tiny_head_options(/*use_memory=*/true));
  randomise(*on, 7);
  ActionCondition c3 = c1;
  c3.memory = torch::randn({2, 4, 10}) * 5;
  EXPECT_GT(test::max_abs_diff(on->sample(c1, 9), on->sample(c3, 9)), 1e-4);
  c1.memory_mask = torch::zeros({2, 4}, torch::kBool);
  c3.memory_mask = c1.memory_mask;
  EXPECT_TRUE(test::all_close(on->sample(c1, 9), on->sample(c3, 9), 1e-6));
}

TEST(DiffusionActionHead, RejectsBadConditions) {
  DiffusionActionHead head(tiny_head_options());
  ActionCondition c = random_head_condition(2);
  c.obs = torch::randn({2, 9, 12});  // N_den = 9 > max_obs_tokens = 8
  EXPECT_THROW(head->encode(c), Error);
  c = random_head_condition(2);
  c.memory = torch::randn({2, 4, 11});
  EXPECT_THROW(head->encode(c), Error);
  c = random_head_condition(2);
  c.proprio = torch::Tensor();
  EXPECT_THROW(head->encode(c), Error);
}

TEST(DiffusionActionHead, TrainingSigmasFollowTheTruncatedLogLogistic) {
  DiffusionActionHead head(tiny_head_options());
  auto gen = at::detail::createCPUGenerator(0);
  torch::manual_seed(0);
  const ActionCondition cond{torch::randn({4000, 6}), torch::randn({4000, 2, 12}), torch::randn({4000, 1, 10}), {},
                             torch::randn({4000, 3})};
  torch::NoGradGuard no_grad;
  const ActionLoss l = head->loss(torch::randn({4000, 8, 7}), cond, gen);
  ASSERT_EQ(l.sigma.size(0), 4000);
  EXPECT_GE(l.sigma.min().item<double>(), 0.001);
  EXPECT_LE(l.sigma.max().item<double>(), 80.0);
  // ln σ is logistic with location ln 0.5 (median σ = 0.5) and scale 0.5 (std π·0.5/√3 ≈ 0.907).
  const at::Tensor ls = l.sigma.log();
  EXPECT_NEAR(l.sigma.median().item<double>(), 0.5, 0.05);
  EXPECT_NEAR(ls.std().item<double>(), M_PI * 0.5 / std::sqrt(3.0), 0.06);
}

TEST(DiffusionActionHead, OverfitsATinyDataset) {
  // Four conditions, each with its own action chunk; after training, sampling recovers each chunk.
  torch::manual_seed(0);
  DiffusionActionHead head(tiny_head_options(/*use_memory=*/true));
  const ActionCondition cond = random_head_condition(4, 21);
  const at::Tensor targets = torch::rand({4, 8, 7}) * 2 - 1;
  torch::optim::AdamW opt(head->parameters(), torch::optim::AdamWOptions(3e-3).weight_decay(0));
  auto gen = at::detail::createCPUGenerator(1);
  double first = 0, last = 0;
  const int steps = 250;
  for (int s = 0; s < steps; ++s) {
    // Repeat the four samples so each step sees several noise levels per chunk.
    ActionCondition rep{cond.language.repeat({6, 1}), cond.obs.repeat({6, 1, 1}), cond.memory.repeat({6, 1, 1}),
                        cond.memory_mask.repeat({6, 1}), cond.proprio.repeat({6, 1})};
    const ActionLoss l = head->loss(targets.repeat({6, 1, 1}), rep, gen);
    opt.zero_grad();
    l.loss.backward();
    opt.step();
    if (s < 20) first += l.loss.item<double>() / 20;
    if (s >= steps - 20) last += l.loss.item<double>() / 20;
  }
  torch::NoGradGuard no_grad;
  const at::Tensor a = head->sample(cond, 5);
  const double err = (a - targets).abs().mean().item<double>();
  std::printf("loss %.4f -> %.4f, mean |sample - target| = %.4f (targets ~ U(-1, 1): 0.67 for a wrong chunk)\n",
              first, last, err);
  EXPECT_LT(last, 0.5 * first);
  EXPECT_LT(err, 0.15);
}

TEST(DiffusionActionHead, NoiseSamplesEqualTheLossOnRepeatedRows) {
  // Encoding once and noising each chunk k times must equal the loss on k adjacent copies of every row.
  DiffusionActionHead head(tiny_head_options());
  randomise(*head, 4);
  torch::NoGradGuard no_grad;
  const ActionCondition cond = random_head_condition(3, 9);
  const at::Tensor actions = torch::randn({3, 8, 7});
  const int64_t k = 4;
  auto rep = [](const at::Tensor& t) { return t.repeat_interleave(4, 0); };
  const ActionCondition copies{rep(cond.language), rep(cond.obs), rep(cond.memory), rep(cond.memory_mask),
                               rep(cond.proprio)};
  auto g1 = at::detail::createCPUGenerator(5), g2 = at::detail::createCPUGenerator(5);
  const ActionLoss shared = head->loss(actions, cond, g1, k);
  const ActionLoss repeated = head->loss(rep(actions), copies, g2);
  ASSERT_EQ(shared.sigma.size(0), 3 * k);
  EXPECT_TRUE(test::all_close(shared.sigma, repeated.sigma, 0));
  EXPECT_NEAR(shared.loss.item<double>(), repeated.loss.item<double>(), 1e-5);
  EXPECT_THROW(head->loss(actions, cond, g1, 0), Error);
}

TEST(AdaLNDecoderLayer, ModulationOfManyStepsSplitsIntoEachStepsOwn) {
  // The sampler modulates every step in one pass and splits the rows: each block is its rows of that pass, and
  // equals the block's own pass (a GEMM over fewer rows may round differently, hence the tolerance); forward()
  // is forward_modulated() on the block's own pass.
  AdaLNDecoderLayer layer(16, 12, 2, 8, 2);
  randomise(*layer, 3);
  torch::NoGradGuard no_grad;
  const at::Tensor cond = torch::randn({3 * 2, 16});  // 3 steps × 2 rows
  const LayerModulation all = layer->modulate(cond);
  const std::vector<LayerModulation> blocks = all.split_rows(2);
  ASSERT_EQ(blocks.size(), 3u);
  const at::Tensor x = torch::randn({2, 5, 16}), ctx = torch::randn({2, 4, 12});
  const at::Tensor mask = torch::tensor({1, 1, 0, 1, 1, 1, 1, 0}, torch::kBool).view({2, 4});
  const nn::KeyValue kv = layer->cross->project_kv(ctx);
  const nn::AttentionMask prepared = nn::AttentionMask::from(mask);
  for (int64_t i = 0; i < 3; ++i) {
    const LayerModulation own = layer->modulate(cond.narrow(0, 2 * i, 2));
    for (size_t k = 0; k < 3; ++k) {
      EXPECT_EQ(blocks[i].shift[k].sizes(), (at::IntArrayRef{2, 1, 16}));
      EXPECT_TRUE(torch::equal(blocks[i].shift[k], all.shift[k].narrow(0, 2 * i, 2)));
      EXPECT_TRUE(torch::equal(blocks[i].scale1[k], all.scale1[k].narrow(0, 2 * i, 2)));
      EXPECT_TRUE(torch::equal(blocks[i].gate[k], all.gate[k].narrow(0, 2 * i, 2)));
      EXPECT_TRUE(test::all_close(blocks[i].shift[k], own.shift[k], 1e-6, 1e-6));
      EXPECT_TRUE(test::all_close(blocks[i].scale1[k], own.scale1[k], 1e-6, 1e-6));
      EXPECT_TRUE(test::all_close(blocks[i].gate[k], own.gate[k], 1e-6, 1e-6));
    }
    const at::Tensor y = layer->forward(x, cond.narrow(0, 2 * i, 2), kv, mask);
    EXPECT_TRUE(torch::equal(layer->forward_modulated(x, own, kv, prepared), y));
    EXPECT_TRUE(test::all_close(layer->forward_modulated(x, blocks[i], kv, prepared), y, 1e-5, 1e-5));
  }
  // A modulation for another batch size is refused by name.
  EXPECT_THROW(layer->forward_modulated(torch::randn({3, 5, 16}), blocks[0], kv, prepared), Error);
}

TEST(DiffusionActionHead, BatchedStepConditioningEqualsDenoisingStepByStep) {
  // sample_from computes every step's adaLN modulation in one pass; the reference runs denoise() per step.
  DiffusionActionHead head(tiny_head_options().num_dec_layers(2).num_steps(6));
  randomise(*head, 17);
  torch::NoGradGuard no_grad;
  const ActionCondition cond = random_head_condition(3);
  const at::Tensor noise = torch::randn({3, 8, 7});
  const EncodedContext ctx = head->encode(cond);
  const at::Tensor sigmas = diffusion::exponential_sigmas(6, head->options.sigma_min(), head->options.sigma_max());
  at::Tensor x = noise * sigmas[0].item<double>();
  for (int64_t i = 0; i + 1 < sigmas.size(0); ++i) {
    const double s = sigmas[i].item<double>(), s_next = sigmas[i + 1].item<double>();
    x = diffusion::ddim_step(x, head->denoise(x, torch::full({3}, s), ctx), s, s_next);
  }
  const at::Tensor fast = head->sample_from(cond, noise);
  EXPECT_TRUE(test::all_close(fast, x, 1e-5, 1e-5));
  // Rows stay independent: the first row alone gives its own actions.
  const ActionCondition first{cond.language.narrow(0, 0, 1), cond.obs.narrow(0, 0, 1), cond.memory.narrow(0, 0, 1),
                              cond.memory_mask.narrow(0, 0, 1), cond.proprio.narrow(0, 0, 1)};
  EXPECT_TRUE(test::all_close(head->sample_from(first, noise.narrow(0, 0, 1)), fast.narrow(0, 0, 1), 1e-5, 1e-5));
}
