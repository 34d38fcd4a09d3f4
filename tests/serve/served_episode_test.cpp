// A served episode equals the Policy runtime driven directly, frame for frame; episodes on one model keep their
// own memory; history stacks equal observe-only frames; reset replays; done follows the gate and t_max.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/serve/served_episode.h"
#include "serve/tiny_policy.h"
#include "support/fixture.h"

using namespace mvam;
using namespace mvam::serve;

namespace {

using mvam::test::kBowl;

policy::Policy tiny_policy() { return test::serve_tiny_policy(); }

// The policy tests' stream: a bright square that moves with the step (and differs per env), drifting proprio.
policy::PolicyObservation observation(int64_t step, int64_t env = 0) {
  at::Tensor img = torch::full({64, 64, 3}, 40 + 20 * env, torch::kByte);
  const int64_t x = (4 * step + 9 * env) % 48;
  img.slice(0, 20, 36).slice(1, x, x + 16).fill_(220);
  return {img, torch::linspace(-0.5, 0.5, 8) + 0.01 * step};
}

std::vector<uint8_t> bytes_of(const at::Tensor& img) {
  const at::Tensor c = img.contiguous();
  return {c.data_ptr<uint8_t>(), c.data_ptr<uint8_t>() + c.numel()};
}

wire::ObservationMessage message(int64_t step, bool infer, int64_t env = 0) {
  const auto o = observation(step, env);
  wire::ObservationMessage m;
  m.has_observation = true;
  m.infer = infer;
  m.image_height = m.image_width = 64;
  m.image = bytes_of(o.agentview_rgb);
  const at::Tensor p = o.proprio.contiguous().to(torch::kFloat);
  m.state.assign(p.data_ptr<float>(), p.data_ptr<float>() + p.numel());
  m.prompt = kBowl;
  return m;
}

at::Tensor actions_of(const wire::PolicyReply& r) {
  return torch::tensor(r.actions).view({r.horizon, r.action_dim});
}

bool replans(int64_t t) { return t % 4 == 0; }

// Chunks of a direct run: infer at every replan step, observe in between.
std::vector<at::Tensor> direct_run(policy::Policy& proto, int64_t steps, int64_t env) {
  policy::Policy p(proto.config(), proto.model(), proto.processor());
  p.reset(1);
  std::vector<at::Tensor> chunks;
  for (int64_t t = 0; t < steps; ++t) {
    if (replans(t)) chunks.push_back(p.infer(observation(t, env), kBowl).actions);
    else p.observe_batch({observation(t, env)}, {kBowl});
  }
  return chunks;
}

}  // namespace

TEST(ServeEpisode, EqualsThePolicyRuntimeDrivenDirectly) {
  policy::Policy proto = tiny_policy();
  const auto expected = direct_run(proto, 10, 0);
  ServedEpisode ep(proto);
  size_t chunk = 0;
  for (int64_t t = 0; t < 10; ++t) {
    const wire::PolicyReply r = ep.handle(message(t, replans(t)));
    EXPECT_EQ(r.step, t + 1);
    EXPECT_EQ(r.has_actions, replans(t));
    if (r.has_actions) {
      EXPECT_TRUE(torch::equal(actions_of(r), expected.at(chunk))) << "chunk " << chunk;
      EXPECT_GT(r.server_timing.at("infer_ms"), 0.0);
      ++chunk;
    }
  }
  EXPECT_EQ(chunk, expected.size());
}

TEST(ServeEpisode, InterleavedEpisodesOnOneModelKeepTheirOwnMemory) {
  policy::Policy proto = tiny_policy();
  const auto a = direct_run(proto, 9, 0), b = direct_run(proto, 9, 1);
  ServedEpisode ea(proto), eb(proto);
  for (int64_t t = 0; t < 9; ++t) {
    const auto ra = ea.handle(message(t, replans(t), 0));
    const auto rb = eb.handle(message(t, replans(t), 1));
    if (replans(t)) {
      EXPECT_TRUE(torch::equal(actions_of(ra), a.at(t / 4))) << "episode a, step " << t;
      EXPECT_TRUE(torch::equal(actions_of(rb), b.at(t / 4))) << "episode b, step " << t;
    }
  }
  // The two streams plan differently, so equal results above are not a coincidence of identical outputs.
  EXPECT_GT(test::max_abs_diff(a.back(), b.back()), 1e-4);
}

TEST(ServeEpisode, AHistoryStackEqualsTheSameFramesObserveOnly) {
  policy::Policy proto = tiny_policy();
  ServedEpisode one_by_one(proto), stacked(proto);
  for (int64_t t = 0; t < 3; ++t) one_by_one.handle(message(t, false));
  const auto r1 = one_by_one.handle(message(3, true));
  wire::ObservationMessage m = message(3, true);
  for (int64_t t = 0; t < 3; ++t) m.history.push_back(message(t, false).image);
  const auto r2 = stacked.handle(m);
  EXPECT_EQ(r2.observed, 4);
  EXPECT_EQ(r2.step, 4);
  EXPECT_TRUE(torch::equal(actions_of(r1), actions_of(r2)));
  // Without the history the memory differs and so does the plan.
  ServedEpisode fresh(proto);
  EXPECT_GT(test::max_abs_diff(actions_of(fresh.handle(message(3, true))), actions_of(r1)), 1e-4);
}

TEST(ServeEpisode, ResetStartsOverAndReplaysTheEpisode) {
  policy::Policy proto = tiny_policy();
  ServedEpisode ep(proto);
  const auto first = ep.handle(message(0, true));
  for (int64_t t = 1; t < 6; ++t) ep.handle(message(t, t == 4));
  wire::ObservationMessage bare;
  bare.reset = true;
  const auto r = ep.handle(bare);
  EXPECT_TRUE(r.reset);
  EXPECT_EQ(r.step, 0);
  EXPECT_FALSE(r.has_actions);
  const auto again = ep.handle(message(0, true));
  EXPECT_EQ(again.step, 1);
  EXPECT_TRUE(torch::equal(actions_of(again), actions_of(first)));
}

TEST(ServeEpisode, AnUnknownInstructionIsRefusedBeforeTheMemorySeesAnything) {
  policy::Policy proto = tiny_policy();
  ServedEpisode ep(proto);
  ep.handle(message(0, false));
  wire::ObservationMessage m = message(1, true);
  m.history.push_back(message(0, false).image);
  m.prompt = "stack the cups";
  try {
    ep.handle(m);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown instruction \"stack the cups\""), std::string::npos) << e.what();
  }
  EXPECT_EQ(ep.step(), 1);
}

TEST(ServeEpisode, DoneFollowsTheGateAndMaxSteps) {
  policy::Policy proto = tiny_policy();
  {
    policy::PolicyConfig c = proto.config();
    c.max_steps = 3;
    policy::Policy short_episodes(c, proto.model(), proto.processor());
    ServedEpisode ep(short_episodes);
    // Gate forced shut so that only t_max can end it.
    torch::NoGradGuard no_grad;
    auto fc2 = proto.model()->cue_gate->fc2;
    fc2->weight.zero_();
    fc2->bias.fill_(-20.0);
    EXPECT_FALSE(ep.handle(message(0, true)).done);
    EXPECT_FALSE(ep.handle(message(1, false)).done);
    const auto r = ep.handle(message(2, false));
    EXPECT_TRUE(r.done);
    EXPECT_EQ(r.stop_reason, "max_steps");
  }
  {
    torch::NoGradGuard no_grad;
    proto.model()->cue_gate->fc2->bias.fill_(20.0);  // q ≈ 1 ≥ τ
    ServedEpisode ep(proto);
    const auto r = ep.handle(message(0, true));
    EXPECT_GT(r.completion, 0.99);
    EXPECT_TRUE(r.done);
    EXPECT_EQ(r.stop_reason, "gate");
  }
}

TEST(ServeEpisode, MetadataDescribesThePolicy) {
  policy::Policy proto = tiny_policy();
  const auto m = describe_policy(proto, wire::WireLimits{});
  EXPECT_TRUE(m.needs_every_frame);
  EXPECT_TRUE(m.has_memory);
  EXPECT_EQ(m.action_horizon, proto.horizon());
  EXPECT_EQ(m.action_dim, 7);
  EXPECT_EQ(m.image_height, 64);
  EXPECT_EQ(m.state_size, 8);
  EXPECT_EQ(m.replan_every, proto.config().replan_every);
  EXPECT_EQ(m.instructions, std::vector<std::string>{kBowl});
  EXPECT_EQ(m.variant, "full");
}
