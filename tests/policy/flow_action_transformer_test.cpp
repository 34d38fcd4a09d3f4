#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/policy/flow_action_transformer.h"
#include "support/fixture.h"
#include "support/randomise.h"

using namespace mvam;
using namespace mvam::policy;

namespace {

using mvam::test::randomise;

FlowActionTransformerOptions tiny_flow_options(bool use_memory = true) {
  return FlowActionTransformerOptions()
      .vis_dim(12).mem_dim(10).lang_dim(6).proprio_dim(3).use_memory(use_memory)
      .action_dim(7).horizon(8).dim(32).num_layers(2).num_heads(2).head_dim(16).ffn_mult(2).num_steps(10);
}

FlowCondition random_flow_condition(int64_t B, int64_t layers = 2, uint64_t seed = 3) {
  torch::manual_seed(seed);
  FlowCondition c;
  for (int64_t l = 0; l < layers; ++l) c.layer_tokens.push_back(torch::randn({B, 5, 12}));
  c.memory = torch::randn({B, 4, 10});
  c.language = torch::randn({B, 6});
  c.proprio = torch::randn({B, 3});
  return c;
}

}  // namespace

TEST(FlowActionTransformer, ShapesAndOneMemoryProjectionPerLayer) {
  FlowActionTransformer fat(tiny_flow_options());
  torch::NoGradGuard no_grad;
  const at::Tensor a = fat->sample(random_flow_condition(3), 1);
  EXPECT_EQ(a.sizes(), (std::vector<int64_t>{3, 8, 7}));
  ASSERT_EQ(fat->memory_proj->size(), 2u);
  EXPECT_EQ(fat->memory_proj[1]->as<torch::nn::Linear>()->weight.sizes(), (std::vector<int64_t>{12, 10}));
  // Layer n cross-attends over [C_vis^(n) ; ρ_n(G)]: 5 visual + 4 memory keys.
  const auto ctx = fat->prepare(random_flow_condition(3));
  EXPECT_EQ(ctx.kv[0].k.size(2), 9);
  EXPECT_EQ(ctx.mask[1].bias.sizes(), (std::vector<int64_t>{3, 1, 1, 9}));
}

TEST(FlowActionTransformer, EulerSamplerMatchesClosedFormForZeroVelocityAndIsSeeded) {
  FlowActionTransformer fat(tiny_flow_options());
  randomise(*fat, 2);
  torch::NoGradGuard no_grad;
  const FlowCondition c = random_flow_condition(2);
  EXPECT_TRUE(torch::equal(fat->sample(c, 4), fat->sample(c, 4)));
  EXPECT_GT(test::max_abs_diff(fat->sample(c, 4), fat->sample(c, 5)), 1e-4);
  // A constant velocity v = b (zero weights, bias b) moves ε by −b over t: 1 → 0.
  fat->action_out->weight.zero_();
  fat->action_out->bias.copy_(torch::arange(7, torch::kFloat));
  const at::Tensor noise = torch::randn({2, 8, 7});
  EXPECT_TRUE(test::all_close(fat->sample_from(c, noise), noise - torch::arange(7, torch::kFloat), 1e-5));
}

TEST(FlowActionTransformer, PathwayTwoOffMakesItIndependentOfMemory) {
  torch::NoGradGuard no_grad;
  FlowCondition c1 = random_flow_condition(2), c2 = c1;
  c2.memory = torch::randn({2, 4, 10}) * 5;
  FlowActionTransformer off(tiny_flow_options(false));
  randomise(*off, 3);
  EXPECT_TRUE(torch::equal(off->sample(c1, 1), off->sample(c2, 1)));
  FlowActionTransformer on(tiny_flow_options(true));
  randomise(*on, 3);
  EXPECT_GT(test::max_abs_diff(on->sample(c1, 1), on->sample(c2, 1)), 1e-4);
}

TEST(FlowActionTransformer, MapsDecoderLayersOntoBackboneLayers) {
  // 4 backbone layers, 2 decoder layers: decoder layer 1 reads backbone layer 2. Changing layer 3 has no effect.
  FlowActionTransformer fat(tiny_flow_options(false));
  randomise(*fat, 4);
  torch::NoGradGuard no_grad;
  FlowCondition c = random_flow_condition(1, 4), d = c;
  d.layer_tokens[3] = torch::randn({1, 5, 12});
  EXPECT_TRUE(torch::equal(fat->sample(c, 2), fat->sample(d, 2)));
  d.layer_tokens[2] = torch::randn({1, 5, 12});
  EXPECT_GT(test::max_abs_diff(fat->sample(c, 2), fat->sample(d, 2)), 1e-4);
  EXPECT_THROW(fat->prepare(FlowCondition{}), Error);
}

TEST(FlowActionTransformer, FlowLossDecreasesOnATinyDataset) {
  torch::manual_seed(0);
  FlowActionTransformer fat(tiny_flow_options());
  const FlowCondition c = random_flow_condition(4, 2, 8);
  const at::Tensor targets = torch::rand({4, 8, 7}) * 2 - 1;
  torch::optim::AdamW opt(fat->parameters(), torch::optim::AdamWOptions(3e-3).weight_decay(0));
  auto gen = at::detail::createCPUGenerator(1);
  FlowCondition rep = c;
  for (auto& t : rep.layer_tokens) t = t.repeat({8, 1, 1});
  rep.memory = c.memory.repeat({8, 1, 1});
  rep.language = c.language.repeat({8, 1});
  rep.proprio = c.proprio.repeat({8, 1});
  double first = 0, last = 0;
  for (int s = 0; s < 200; ++s) {
    const ActionLoss l = fat->loss(targets.repeat({8, 1, 1}), rep, gen);
    opt.zero_grad();
    l.loss.backward();
    opt.step();
    if (s < 20) first += l.loss.item<double>() / 20;
    if (s >= 180) last += l.loss.item<double>() / 20;
  }
  torch::NoGradGuard no_grad;
  const double err = (fat->sample(c, 3) - targets).abs().mean().item<double>();
  std::printf("flow loss %.4f -> %.4f, mean |sample - target| = %.4f\n", first, last, err);
  EXPECT_LT(last, 0.5 * first);
  EXPECT_LT(err, 0.25);
}

TEST(FlowActionTransformer, NoiseSamplesEqualTheLossOnRepeatedRows) {
  FlowActionTransformer fat(tiny_flow_options());
  randomise(*fat, 6);
  torch::NoGradGuard no_grad;
  const FlowCondition c = random_flow_condition(3, 2, 9);
  const at::Tensor actions = torch::randn({3, 8, 7});
  auto rep = [](const at::Tensor& t) { return t.repeat_interleave(4, 0); };
  FlowCondition copies = c;
  for (auto& t : copies.layer_tokens) t = rep(t);
  copies.memory = rep(c.memory);
  copies.language = rep(c.language);
  copies.proprio = rep(c.proprio);
  auto g1 = at::detail::createCPUGenerator(5), g2 = at::detail::createCPUGenerator(5);
  const ActionLoss shared = fat->loss(actions, c, g1, 4);
  const ActionLoss repeated = fat->loss(rep(actions), copies, g2);
  ASSERT_EQ(shared.sigma.size(0), 12);
  EXPECT_TRUE(test::all_close(shared.sigma, repeated.sigma, 0));
  EXPECT_NEAR(shared.loss.item<double>(), repeated.loss.item<double>(), 1e-5);
  EXPECT_THROW(fat->loss(actions, c, g1, 0), Error);
}

TEST(FlowActionTransformer, BatchedStepConditioningEqualsEulerStepByStep) {
  // sample_from computes every step's modulation in one pass; the reference runs velocity() per Euler step.
  FlowActionTransformer fat(tiny_flow_options().num_steps(5));
  randomise(*fat, 9);
  torch::NoGradGuard no_grad;
  const FlowCondition c = random_flow_condition(3);
  const at::Tensor noise = torch::randn({3, 8, 7});
  const auto ctx = fat->prepare(c);
  at::Tensor x = noise;
  for (int64_t i = 0; i < 5; ++i) x = x - 0.2 * fat->velocity(x, torch::full({3}, 1.0 - i / 5.0), ctx);
  EXPECT_TRUE(test::all_close(fat->sample_from(c, noise), x, 1e-5, 1e-5));
}
