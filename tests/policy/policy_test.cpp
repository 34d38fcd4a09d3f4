#include <gtest/gtest.h>

#include <limits>

#include <torch/cuda.h>
#include <torch/torch.h>

#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/policy/action_chunker.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/policy/policy_model.h"
#include "support/fixture.h"

using namespace mvam;
using namespace mvam::policy;

namespace {

using mvam::test::tiny_config;

using mvam::test::kBowl;

// A plain-tensor observation stream: a bright square that moves with the step, proprio that drifts.
PolicyObservation observation(int64_t step, int64_t env = 0) {
  at::Tensor img = torch::full({64, 64, 3}, 40 + 20 * env, torch::kByte);
  const int64_t x = (4 * step + 9 * env) % 48;
  img.slice(0, 20, 36).slice(1, x, x + 16).fill_(220);
  return {img, torch::linspace(-0.5, 0.5, 8) + 0.01 * step};
}

// Forces the Cue Gate's output: logit = fc2 bias when fc2's weight is zero.
void force_gate(Policy& p, double logit) {
  torch::NoGradGuard no_grad;
  p.model()->cue_gate->fc2->weight.zero_();
  p.model()->cue_gate->fc2->bias.fill_(logit);
}

}  // namespace

TEST(Policy, InferReturnsAChunkGateAndTimings) {
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  p.reset();
  const PolicyOutput out = p.infer(observation(0), kBowl);
  EXPECT_EQ(out.actions.sizes(), (std::vector<int64_t>{8, 7}));
  EXPECT_TRUE(torch::isfinite(out.actions).all().item<bool>());
  EXPECT_GE(out.completion, 0.0);
  EXPECT_LE(out.completion, 1.0);
  EXPECT_GT(out.timing.total_ms, 0.0);
  EXPECT_GT(out.timing.backbone_ms, 0.0);
  EXPECT_GE(out.timing.total_ms, out.timing.backbone_ms + out.timing.action_ms);
  EXPECT_EQ(p.steps_seen(), 1);
}

TEST(Policy, RunsAFullEpisodeAndStopsOnTheGate) {
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  // Gate forced shut (q ≈ 0): the episode runs to t_max with a replan every 4 steps.
  force_gate(p, -50.0);
  ActionChunker chunker(p, 1, /*max_steps=*/20, /*replan_every=*/4);
  int replans = 0;
  while (!chunker.all_done()) {
    const ChunkStep s = chunker.step({observation(chunker.steps())}, {kBowl});
    EXPECT_EQ(s.actions.sizes(), (std::vector<int64_t>{1, 7}));
    replans += s.replanned;
  }
  EXPECT_EQ(chunker.steps(), 20);
  EXPECT_EQ(replans, 5);
  EXPECT_EQ(chunker.reason(0), StopReason::kMaxSteps);
  EXPECT_EQ(p.steps_seen(), 20);  // every frame reached the memory
  EXPECT_EQ(chunker.gate_trace(0).size(), 20u);

  // Gate forced open (q ≈ 1): the episode stops at the first replan.
  force_gate(p, 50.0);
  chunker.reset();
  const ChunkStep s = chunker.step({observation(0)}, {kBowl});
  EXPECT_TRUE(s.replanned);
  EXPECT_EQ(s.reason[0], StopReason::kGate);
  EXPECT_TRUE(chunker.all_done());
  EXPECT_THROW(chunker.step({observation(1)}, {kBowl}), Error);

  // Gate opening mid-episode: it fires at the first replan after it opens (step 9 = third plan).
  force_gate(p, -50.0);
  chunker.reset();
  while (!chunker.all_done()) {
    if (chunker.steps() == 6) force_gate(p, 50.0);
    chunker.step({observation(chunker.steps())}, {kBowl});
  }
  EXPECT_EQ(chunker.reason(0), StopReason::kGate);
  EXPECT_EQ(chunker.steps(), 9);
}

TEST(Policy, ChunkerHandsOutTheChunkInOrder) {
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  force_gate(p, -50.0);
  // Reference chunk from a direct call on a fresh episode.
  p.reset();
  const at::Tensor chunk = p.infer(observation(0), kBowl).actions;
  ActionChunker chunker(p, 1, 8, 4);
  for (int64_t t = 0; t < 4; ++t) {
    const ChunkStep s = chunker.step({observation(t)}, {kBowl});
    EXPECT_TRUE(test::all_close(s.actions[0], chunk[t], 1e-6)) << "step " << t;
  }
}

// A stopped environment costs no more compute: after end() (or a gate stop) the policy plans for the running
// environments only, and they get the actions they get when every environment is still computed.
TEST(Policy, ChunkerStopsComputingEndedEnvironments) {
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  force_gate(p, -50.0);
  const std::vector<std::string> instr(3, kBowl);
  const auto frames = [](int64_t t) {
    return std::vector<PolicyObservation>{observation(t, 0), observation(t, 1), observation(t, 2)};
  };
  std::vector<at::Tensor> want;
  {
    ActionChunker ref(p, 3, 12, 4);
    ref.compute_stopped(true);
    ref.reset();
    for (int64_t t = 0; t < 12; ++t) {
      if (t == 3) ref.end(1);
      want.push_back(ref.step(frames(t), instr).actions);
      EXPECT_EQ(p.batch_size(), 3);
    }
  }
  ActionChunker chunker(p, 3, 12, 4);
  for (int64_t t = 0; t < 12; ++t) {
    if (t == 3) chunker.end(1);
    const ChunkStep s = chunker.step(frames(t), instr);
    EXPECT_EQ(p.batch_size(), t < 3 ? 3 : 2) << "step " << t;
    for (int64_t b : {0, 2}) EXPECT_TRUE(test::all_close(s.actions[b], want[t][b], 1e-5)) << "step " << t << " env " << b;
    EXPECT_EQ(s.reason[1], t < 3 ? StopReason::kRunning : StopReason::kEnded);
  }
  EXPECT_TRUE(chunker.all_done());
  EXPECT_EQ(to_string(StopReason::kEnded), "ended");
  EXPECT_THROW(chunker.step(frames(12), instr), Error);
  chunker.reset();
  EXPECT_EQ(p.batch_size(), 3);
  EXPECT_THROW(chunker.step({observation(0, 0)}, {kBowl}), Error);  // one observation per environment
}

TEST(Policy, BatchedEnvironmentsKeepTheirMemoriesApart) {
  Policy p = Policy::from_config(tiny_config(), {kBowl, "swap the 2 bowls on their plates using the empty plate"});
  const std::vector<std::string> instr{kBowl, "swap the 2 bowls on their plates using the empty plate"};
  // Run env 0 with the same stream twice, next to two different env-1 streams: env 0's outputs must not change.
  auto run = [&](int64_t env1_offset) {
    p.reset(2);
    BatchPolicyOutput out;
    for (int64_t t = 0; t < 5; ++t) out = p.infer_batch({observation(t, 0), observation(t + env1_offset, 1)}, instr);
    return out;
  };
  const BatchPolicyOutput a = run(0), b = run(7);
  EXPECT_EQ(a.actions.sizes(), (std::vector<int64_t>{2, 8, 7}));
  EXPECT_TRUE(test::all_close(a.actions[0], b.actions[0], 1e-5));
  EXPECT_NEAR(a.completion[0].item<double>(), b.completion[0].item<double>(), 1e-6);
  EXPECT_GT(test::max_abs_diff(a.completion[1], b.completion[1]) + test::max_abs_diff(a.actions[1], b.actions[1]), 1e-6);
  // reset() replays an episode exactly.
  const BatchPolicyOutput c = run(0);
  EXPECT_TRUE(torch::equal(a.actions, c.actions));
}

// policy.batch_threads splits a batched call's environments over threads by rows: each row's result is what the
// caller's thread alone computes, for every variant and backbone, through observe-only steps and replans.
TEST(Policy, BatchThreadsGiveEveryRowTheSameResult) {
  for (const char* backbone : {"unet", "dit"}) {
    core::Config cfg = tiny_config();
    cfg.set(std::string("run.backbone=\"") + backbone + "\"");
    Policy p = Policy::from_config(cfg, {kBowl});
    const std::vector<std::string> instr(3, kBowl);
    const auto run = [&](int64_t threads) {
      p.set_batch_threads(threads);
      p.reset(3);
      std::vector<at::Tensor> actions, completion;
      for (int64_t t = 0; t < 4; ++t) {
        const std::vector<PolicyObservation> obs{observation(t, 0), observation(t, 1), observation(t, 2)};
        if (t == 1) {
          p.observe_batch(obs, instr);
          continue;
        }
        const BatchPolicyOutput out = p.infer_batch(obs, instr);
        actions.push_back(out.actions);
        completion.push_back(out.completion);
      }
      return std::make_pair(torch::stack(actions), torch::stack(completion));
    };
    const auto one = run(1), two = run(2), three = run(3);
    EXPECT_EQ(p.batch_threads(), 3);
    SCOPED_TRACE(backbone);
    EXPECT_TRUE(test::all_close(two.first, one.first, 1e-5, 1e-5));
    EXPECT_TRUE(test::all_close(three.first, one.first, 1e-5, 1e-5));
    EXPECT_TRUE(test::all_close(three.second, one.second, 1e-6, 1e-6));
    EXPECT_TRUE(torch::equal(run(2).first, two.first));  // and replays exactly
  }
  core::Config bad = tiny_config();
  bad.set("policy.batch_threads=-1", /*allow_new=*/true);
  EXPECT_THROW(Policy::from_config(bad, {kBowl}), Error);
}

TEST(Policy, RejectsBadObservationsAndUnknownInstructions) {
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  EXPECT_THROW(p.infer(observation(0), kBowl), Error);  // no reset()
  p.reset();
  PolicyObservation o = observation(0);
  o.agentview_rgb = torch::zeros({32, 32, 3}, torch::kByte);
  EXPECT_THROW(p.infer(o, kBowl), Error);
  o = observation(0);
  o.agentview_rgb = o.agentview_rgb.to(torch::kFloat);
  EXPECT_THROW(p.infer(o, kBowl), Error);
  o = observation(0);
  o.proprio[3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(p.infer(o, kBowl), Error);
  try {
    p.infer(observation(0), "stack the red block on the blue block");
    ADD_FAILURE() << "unknown instruction accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown instruction"), std::string::npos) << e.what();
  }
  EXPECT_THROW(p.infer_batch({observation(0), observation(0)}, {kBowl, kBowl}), Error);  // reset(1) but 2 envs
}

TEST(Policy, SaveLoadRoundTripsWeightsStatisticsAndVocabulary) {
  test::TempDir dir;
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  p.save(dir.file("policy.safetensors"));
  Policy q = Policy::load(dir.file("policy.safetensors"));
  EXPECT_EQ(q.processor().instructions(), std::vector<std::string>{kBowl});
  p.reset();
  q.reset();
  const PolicyOutput a = p.infer(observation(0), kBowl), b = q.infer(observation(0), kBowl);
  EXPECT_TRUE(test::all_close(a.actions, b.actions, 1e-6));
  EXPECT_NEAR(a.completion, b.completion, 1e-7);
  q.reset();
  EXPECT_THROW(q.infer(observation(0), "open the drawer"), Error);
}

TEST(Policy, EveryVariantAndBackboneRunsAnEpisodeStep) {
  for (const std::string backbone : {"unet", "dit"}) {
    for (const std::string variant : {"none", "pathway1", "pathway2", "full"}) {
      SCOPED_TRACE(backbone + "/" + variant);
      Policy p = Policy::from_config(tiny_config(backbone, variant), {kBowl});
      EXPECT_EQ(p.model()->has_memory(), variant != "none");
      EXPECT_EQ(static_cast<bool>(p.model()->action_head), backbone == "unet");
      EXPECT_EQ(static_cast<bool>(p.model()->action_transformer), backbone == "dit");
      const bool pathway2 = variant == "pathway2" || variant == "full";
      if (backbone == "unet") EXPECT_EQ(p.model()->action_head->options.use_memory(), pathway2);
      else EXPECT_EQ(p.model()->action_transformer->options.use_memory(), pathway2);
      if (p.model()->has_memory()) force_gate(p, -50.0);  // an untrained gate may fire at once
      ActionChunker chunker(p, 2, 3, 2);
      while (!chunker.all_done())
        chunker.step({observation(chunker.steps(), 0), observation(chunker.steps(), 1)}, {kBowl, kBowl});
      EXPECT_EQ(chunker.steps(), 3);
      if (variant == "none") EXPECT_EQ(chunker.gate_trace(0)[0], 0.0);  // no gate without memory
    }
  }
}

// `--preset paper` builds for both backbones with the paper's memory sizes (UNet K = 16, d = 384, d_vis = 1280; DiT
// K = 32, d = 1024, d_vis = 2048). Built in full it needs 3.5 / 11 GB, so the backbones are cut to one level / one
// block, keeping every width the memory meets (text 1024, pooled features, DiT width 2048), and the encoders are
// the built-in stand-ins of the same widths (CLIP needs weights). The full-size counts are analytic
// (VideoBackbone.PaperPresetIsCountedWithoutBuildingIt).
TEST(PolicyModel, PaperPresetBuildsForBothBackbonesWithThePapersMemorySizes) {
  struct Case { const char* backbone; int64_t K, d, d_vis; };
  for (const Case& c : {Case{"unet", 16, 384, 1280}, Case{"dit", 32, 1024, 2048}}) {
    SCOPED_TRACE(c.backbone);
    core::Config cfg = core::Config::load_preset("paper");
    cfg.set(std::string("run.backbone=\"") + c.backbone + "\"");
    for (const char* cut : {"frame_encoder.kind=\"random_conv\"", "text_encoder.kind=\"hash\"",
                            "autoencoder.base_channels=8", "unet.channel_mult=[4]", "unet.num_res_blocks=1",
                            "unet.attention_levels=[0]", "unet.ffn_mult=1", "dit.depth=1", "dit.ffn_mult=1"})
      cfg.set(cut);
    torch::NoGradGuard no_grad;
    PolicyModel m(cfg);
    ASSERT_TRUE(m->has_memory());
    EXPECT_EQ(m->recap->latents.sizes(), (at::IntArrayRef{c.K, c.d}));
    EXPECT_EQ(m->cue_gate->vis_proj->weight.sizes(), (at::IntArrayRef{256, c.d_vis}));
    EXPECT_EQ(m->backbone->feature_dims().pooled_dim, c.d_vis);
    EXPECT_EQ(m->no_memory(1).tokens.sizes(), (at::IntArrayRef{1, c.K, c.d}));
    // Pathway 1 reads d-wide tokens: the UNet's memory K/V, the DiT's projection into the text tokens.
    const auto params = m->backbone->module()->named_parameters();
    int64_t pathway1 = 0;
    for (const auto& n : m->backbone->memory_parameter_names()) {
      const at::Tensor& p = params[n];
      if (p.dim() == 2) EXPECT_EQ(p.size(1), c.d) << n;
      pathway1 += p.numel();
    }
    EXPECT_GT(pathway1, 0);
    // Pathway 2: the decoder of each family reads G at width d.
    if (std::string(c.backbone) == "unet") EXPECT_EQ(m->action_head->options.mem_dim(), c.d);
    else EXPECT_EQ(m->action_transformer->options.mem_dim(), c.d);
    EXPECT_EQ(core::count_parameters(*m->recap), memory::parameter_counts(m->memory_config)[0].second);
  }
}

TEST(Policy, LoadAcceptsRuntimeOverridesOnly) {
  test::TempDir dir;
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  p.save(dir.file("policy.safetensors"));
  Policy q = Policy::load(dir.file("policy.safetensors"),
                          {"policy.replan_every=2", "cue_gate.tau = 0.8", "policy.batch_threads=2"});
  EXPECT_EQ(q.config().replan_every, 2);
  EXPECT_EQ(q.batch_threads(), 2);
  EXPECT_DOUBLE_EQ(q.config().tau, 0.8);
  EXPECT_EQ(Policy::load(dir.file("policy.safetensors")).config().replan_every, p.config().replan_every);
  // Architecture keys would not match the weights; out-of-range runtime values fail validation.
  EXPECT_THROW(Policy::load(dir.file("policy.safetensors"), {"action_head.dim=64"}), Error);
  EXPECT_THROW(Policy::load(dir.file("policy.safetensors"), {"policy.replan_every=99"}), Error);
}

// run.device is a runtime setting: the same checkpoint runs on the CPU or a GPU, with the same actions.
TEST(Policy, LoadRunsOnTheDeviceRunDeviceNames) {
  test::TempDir dir;
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  p.save(dir.file("policy.safetensors"));
  Policy cpu = Policy::load(dir.file("policy.safetensors"), {"run.device=\"cpu\""});
  EXPECT_TRUE(cpu.model()->device().is_cpu());
  // A checkpoint trained on a GPU (its config says run.device = "cuda") runs on the CPU unless told otherwise.
  {
    core::Config trained_on_gpu = tiny_config();
    trained_on_gpu.set("run.device=\"cuda\"");
    core::CheckpointInfo info;
    info.config_toml = trained_on_gpu.to_toml();
    info.extra_json = R"({"label": "stage2"})";
    core::save_checkpoint(dir.file("gpu_trained.safetensors"), *p.model(), nullptr, info);
    Policy q = Policy::load(dir.file("gpu_trained.safetensors"));
    EXPECT_TRUE(q.model()->device().is_cpu());
    q.reset();
    EXPECT_TRUE(torch::isfinite(q.infer(observation(0), kBowl).actions).all().item<bool>());
  }
  if (!torch::cuda::is_available()) {
    try {
      Policy::load(dir.file("policy.safetensors"), {"run.device=\"cuda\""});
      FAIL() << "a CUDA policy loaded on a machine without CUDA";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("run.device = \"cuda\""), std::string::npos) << e.what();
    }
    GTEST_SKIP() << "no CUDA device here: the GPU half runs under scripts/gpu_check.sh";
  }
  for (const std::string backbone : {"unet", "dit"}) {
    Policy a = Policy::from_config(tiny_config(backbone), {kBowl});
    a.save(dir.file(backbone + ".safetensors"));
    Policy b = Policy::load(dir.file(backbone + ".safetensors"), {"run.device=\"cuda\""});
    EXPECT_TRUE(b.model()->device().is_cuda());
    a.reset();
    b.reset();
    for (int64_t t = 0; t < 3; ++t) {
      const PolicyOutput x = a.infer(observation(t), kBowl), y = b.infer(observation(t), kBowl);
      EXPECT_TRUE(y.actions.device().is_cpu());
      EXPECT_TRUE(test::all_close(x.actions, y.actions, 1e-3)) << backbone << " step " << t;
      EXPECT_NEAR(x.completion, y.completion, 1e-4) << backbone << " step " << t;
    }
  }
}

TEST(Policy, ObservedFramesGetTheirLatentsAtTheNextInferInOneBatch) {
  Policy p = Policy::from_config(tiny_config(), {kBowl});
  // The batched latents equal one frame at a time (what an observe-only step used to compute).
  std::vector<at::Tensor> images;
  for (int64_t t = 0; t < 3; ++t)
    images.push_back(p.processor().preprocess({observation(t)}, {kBowl}).images);
  const at::Tensor batched = p.model()->frame_latents(torch::cat(images, 0));
  for (int64_t t = 0; t < 3; ++t)
    EXPECT_TRUE(test::all_close(batched.narrow(0, t, 1), p.model()->frame_latents(images[t]), 1e-5, 1e-5));
  // Frames observed without infer() reach the backbone's context (memory off, so the context is the only way):
  // the chunk after them differs from the chunk of an episode that starts at the same frame; a replay is exact.
  Policy q = Policy::from_config(tiny_config("unet", "none"), {kBowl});
  {
    // Fresh adaLN-Zero decoders ignore their conditioning; perturb every weight so the context reaches the actions.
    torch::NoGradGuard no_grad;
    torch::manual_seed(5);
    for (auto& w : q.model()->parameters()) w.add_(torch::randn_like(w) * 0.05);
  }
  auto run = [&](bool observe_first) {
    q.reset();
    if (observe_first)
      for (int64_t t = 0; t < 3; ++t) q.observe_batch({observation(t)}, {kBowl});
    return q.infer(observation(3), kBowl);
  };
  const PolicyOutput with = run(true), without = run(false), again = run(true);
  EXPECT_GT(test::max_abs_diff(with.actions, without.actions), 1e-6);
  EXPECT_TRUE(torch::equal(with.actions, again.actions));
  EXPECT_GT(with.timing.frame_encoder_ms, 0.0);
}
