// Policy::infer_rows: episodes of different lengths and histories planned in one batched call give what each
// episode's policy gives alone (the policy server's batching across connections), call after call.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/policy/policy.h"
#include "support/fixture.h"

using namespace mvam;
using namespace mvam::policy;

namespace {

using mvam::test::tiny_config;

using mvam::test::kBowl;

PolicyObservation env_observation(int64_t step, int64_t env) {
  at::Tensor img = torch::full({64, 64, 3}, 40 + 20 * env, torch::kByte);
  const int64_t x = (4 * step + 9 * env) % 48;
  img.slice(0, 20, 36).slice(1, x, x + 16).fill_(220);
  return {img, torch::linspace(-0.5, 0.5, 8) + 0.01 * step + 0.1 * env};
}

// A fresh single-episode policy over `proto`'s model (as the server makes one per connection).
Policy episode_of(Policy& proto) {
  Policy p(proto.config(), proto.model(), proto.processor());
  p.reset(1);
  return p;
}

}  // namespace

TEST(PolicyRows, BatchedRowsEqualEachEpisodeAlone) {
  for (const std::string backbone : {"unet", "dit"})
    for (const std::string variant : {"full", "none"}) {
      SCOPED_TRACE(backbone + "/" + variant);
      Policy proto = Policy::from_config(tiny_config(backbone, variant), {kBowl});
      {
        // Zero-initialised output layers would make every row's actions alike; perturb so rows depend on inputs.
        torch::NoGradGuard no_grad;
        torch::manual_seed(1);
        for (auto& w : proto.model()->parameters()) w.add_(torch::randn_like(w) * 0.05);
      }
      // Three episodes that have seen 4, 9 and 1 frames; `alone` and `together` see the same frames.
      const std::vector<int64_t> seen{4, 9, 1};
      std::vector<Policy> alone, together;
      for (size_t e = 0; e < seen.size(); ++e) {
        alone.push_back(episode_of(proto));
        together.push_back(episode_of(proto));
        for (int64_t t = 0; t + 1 < seen[e]; ++t)
          for (auto* p : {&alone.back(), &together.back()})
            p->observe_batch({env_observation(t, static_cast<int64_t>(e))}, {kBowl});
      }
      for (int round = 0; round < 2; ++round) {
        SCOPED_TRACE("call " + std::to_string(round));
        std::vector<PolicyObservation> obs;
        std::vector<Policy*> rows;
        for (size_t e = 0; e < seen.size(); ++e) {
          obs.push_back(env_observation(seen[e] - 1 + round, static_cast<int64_t>(e)));
          rows.push_back(&together[e]);
        }
        const std::vector<PolicyOutput> got = Policy::infer_rows(rows, obs, {kBowl, kBowl, kBowl});
        ASSERT_EQ(got.size(), seen.size());
        for (size_t e = 0; e < seen.size(); ++e) {
          const PolicyOutput want = alone[e].infer(obs[e], kBowl);
          EXPECT_TRUE(test::all_close(got[e].actions, want.actions, 1e-4))
              << "episode " << e << ": max |diff| " << test::max_abs_diff(got[e].actions, want.actions);
          EXPECT_NEAR(got[e].completion, want.completion, 1e-5) << "episode " << e;
          EXPECT_EQ(together[e].steps_seen(), alone[e].steps_seen());
        }
        // Episodes differ, so their rows differ (the batch did not mix them up).
        EXPECT_FALSE(test::all_close(got[0].actions, got[1].actions, 1e-3));
      }
    }
}

TEST(PolicyRows, RowsMustShareOneModelAndBeSingleEpisodes) {
  Policy a = Policy::from_config(tiny_config("unet", "full"), {kBowl});
  Policy b = Policy::from_config(tiny_config("unet", "full"), {kBowl});
  a.reset(1);
  b.reset(1);
  const auto o = env_observation(0, 0);
  EXPECT_THROW(Policy::infer_rows({&a, &b}, {o, o}, {kBowl, kBowl}), Error);
  Policy c = episode_of(a);
  c.reset(2);
  EXPECT_THROW(Policy::infer_rows({&a, &c}, {o, o}, {kBowl, kBowl}), Error);
  EXPECT_THROW(Policy::infer_rows({&a}, {o, o}, {kBowl}), Error);
  EXPECT_EQ(Policy::infer_rows({&a}, {o}, {kBowl}).size(), 1u);
}

// keep_rows: rows of a lockstep batch whose episodes ended stop being computed, and the kept rows compute what they
// would have computed in the whole batch (noise, memory, context frames), observe-only steps and replans alike.
TEST(PolicyRows, KeptRowsComputeWhatTheWholeBatchComputes) {
  for (const std::string backbone : {"unet", "dit"})
    for (const std::string variant : {"full", "none"})
      for (const bool shuffled : {false, true}) {
        if (shuffled && variant == "none") continue;
        SCOPED_TRACE(backbone + "/" + variant + (shuffled ? "/shuffled" : ""));
        core::Config cfg = tiny_config(backbone, variant);
        if (shuffled) cfg.set("recap.shuffle_history=true", /*allow_new=*/true);
        Policy whole = Policy::from_config(cfg, {kBowl});
        {
          torch::NoGradGuard no_grad;
          torch::manual_seed(2);
          for (auto& w : whole.model()->parameters()) w.add_(torch::randn_like(w) * 0.05);
        }
        Policy part(whole.config(), whole.model(), whole.processor());
        const int64_t B = 4;
        whole.reset(B);
        part.reset(B);
        const auto frames = [](int64_t t, const std::vector<int64_t>& rows) {
          std::vector<PolicyObservation> o;
          for (int64_t r : rows) o.push_back(env_observation(t, r));
          return o;
        };
        const std::vector<int64_t> all{0, 1, 2, 3};
        const std::vector<std::string> instr(B, kBowl);
        // Step 0 plans for every row; row 1 ends; steps 1-2 observe; row 3 ends; step 3 plans for rows 0 and 2.
        whole.infer_batch(frames(0, all), instr);
        part.infer_batch(frames(0, all), instr);
        part.keep_rows({0, 2, 3});
        EXPECT_EQ(part.batch_size(), 3);
        for (int64_t t = 1; t <= 2; ++t) {
          whole.observe_batch(frames(t, all), instr);
          part.observe_batch(frames(t, {0, 2, 3}), {kBowl, kBowl, kBowl});
        }
        part.keep_rows({0, 2});
        const BatchPolicyOutput want = whole.infer_batch(frames(3, all), instr);
        const BatchPolicyOutput got = part.infer_batch(frames(3, {0, 2}), {kBowl, kBowl});
        ASSERT_EQ(got.actions.size(0), 2);
        for (int64_t i = 0; i < 2; ++i) {
          const int64_t row = i == 0 ? 0 : 2;
          EXPECT_TRUE(test::all_close(got.actions[i], want.actions[row], 1e-5)) << "row " << row;
          EXPECT_NEAR(got.completion[i].item<double>(), want.completion[row].item<double>(), 1e-6) << "row " << row;
        }
        EXPECT_EQ(part.steps_seen(), whole.steps_seen());
      }
}

TEST(PolicyRows, KeepRowsRefusesRowsThatAreNotStillComputed) {
  Policy p = Policy::from_config(tiny_config("unet", "full"), {kBowl});
  EXPECT_THROW(p.keep_rows({0}), Error);  // before reset()
  p.reset(3);
  EXPECT_EQ(p.kept_rows(), (std::vector<int64_t>{0, 1, 2}));
  EXPECT_THROW(p.keep_rows({}), Error);
  EXPECT_THROW(p.keep_rows({2, 1}), Error);
  EXPECT_THROW(p.keep_rows({0, 3}), Error);
  p.keep_rows({0, 2});
  EXPECT_THROW(p.keep_rows({1}), Error);  // row 1 was dropped
  EXPECT_THROW(p.infer_batch({env_observation(0, 0)}, {kBowl}), Error);  // two rows are computed
  p.reset(2);
  EXPECT_EQ(p.kept_rows(), (std::vector<int64_t>{0, 1}));
}
