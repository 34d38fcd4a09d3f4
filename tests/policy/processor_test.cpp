#include <gtest/gtest.h>

#include <limits>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/policy/processor.h"
#include "support/fixture.h"

using namespace mvam;
using namespace mvam::policy;

namespace {
using mvam::test::kBowl;

PolicyProcessor make_processor() {
  NormStats a{torch::tensor({0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f}), torch::full({7}, 2.f)};
  NormStats p{torch::tensor({1.f, -1.f}), torch::tensor({0.5f, 4.f})};
  return PolicyProcessor(ProcessorOptions().image_height(4).image_width(6).proprio_dim(2), a, p, {kBowl, "other"});
}

PolicyObservation good_obs() {
  return {torch::full({4, 6, 3}, 255, torch::kByte), torch::tensor({2.f, 3.f})};
}
}  // namespace

TEST(NormStats, FromDataNormalisesAndRoundTrips) {
  const at::Tensor data = torch::tensor({{1.f, 10.f}, {3.f, 10.f}});
  const NormStats s = NormStats::from_data(data);
  EXPECT_TRUE(test::all_close(s.mean, torch::tensor({2.f, 10.f})));
  EXPECT_TRUE(test::all_close(s.std, torch::tensor({1.f, 1e-4f})));  // constant dim clamped
  EXPECT_TRUE(test::all_close(s.normalize(data), torch::tensor({{-1.f, 0.f}, {1.f, 0.f}})));
  const at::Tensor x = torch::randn({5, 2});
  EXPECT_TRUE(test::all_close(s.unnormalize(s.normalize(x)), x, 1e-4));
}

TEST(PolicyProcessor, PreprocessBatchesImagesProprioAndInstructions) {
  const PolicyProcessor proc = make_processor();
  PolicyObservation o2 = good_obs();
  o2.agentview_rgb = torch::zeros({4, 6, 3}, torch::kByte);
  const ProcessedBatch b = proc.preprocess({good_obs(), o2}, {kBowl, "other"});
  EXPECT_EQ(b.images.sizes(), (std::vector<int64_t>{2, 3, 4, 6}));
  EXPECT_FLOAT_EQ(b.images[0].max().item<float>(), 1.f);   // 255 → 1
  EXPECT_FLOAT_EQ(b.images[1].min().item<float>(), -1.f);  // 0 → −1
  EXPECT_TRUE(test::all_close(b.proprio[0], torch::tensor({2.f, 1.f})));  // (2−1)/0.5, (3+1)/4
  EXPECT_TRUE(torch::equal(b.instruction_ids, torch::tensor({0, 1}, torch::kLong)));
  EXPECT_TRUE(test::all_close(proc.unnormalize_actions(torch::ones({1, 7})),
                              torch::tensor({{2.f, 3.f, 4.f, 5.f, 6.f, 7.f, 8.f}})));
}

TEST(PolicyProcessor, RejectsBadObservationsWithClearErrors) {
  const PolicyProcessor proc = make_processor();
  auto expect_error = [&](PolicyObservation o, const std::string& instruction, const std::string& needle) {
    try {
      proc.preprocess({o}, {instruction});
      ADD_FAILURE() << "no error for " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  PolicyObservation o = good_obs();
  o.agentview_rgb = torch::zeros({6, 4, 3}, torch::kByte);
  expect_error(o, kBowl, "agentview_rgb");
  o = good_obs();
  o.agentview_rgb = torch::zeros({4, 6, 3}, torch::kFloat);
  expect_error(o, kBowl, "uint8");
  o = good_obs();
  o.proprio = torch::tensor({1.f, std::numeric_limits<float>::quiet_NaN()});
  expect_error(o, kBowl, "NaN");
  o = good_obs();
  o.proprio = torch::tensor({1, 2}, torch::kLong);
  expect_error(o, kBowl, "float");
  o = good_obs();
  o.proprio = torch::tensor({1.f, 2.f, 3.f});
  expect_error(o, kBowl, "proprio");
  expect_error(good_obs(), "stack the blocks", "unknown instruction");
  EXPECT_THROW(proc.preprocess({good_obs()}, {kBowl, kBowl}), Error);
}

TEST(PolicyProcessor, StateRoundTrips) {
  const PolicyProcessor proc = make_processor();
  const PolicyProcessor back = PolicyProcessor::from_state(proc.state(), proc.metadata_json());
  EXPECT_TRUE(torch::equal(back.action_stats().std, proc.action_stats().std));
  EXPECT_TRUE(torch::equal(back.proprio_stats().mean, proc.proprio_stats().mean));
  EXPECT_EQ(back.instructions(), proc.instructions());
  EXPECT_EQ(back.options().image_width(), 6);
  EXPECT_THROW(PolicyProcessor::from_state({}, proc.metadata_json()), Error);
  EXPECT_THROW(PolicyProcessor::from_state(proc.state(), "{"), Error);
}
