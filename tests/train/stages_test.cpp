// Autoencoder, embedding cache, Stage 1 and Stage 2 on the tiny preset and a synthetic two-task dataset.
#include <algorithm>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <map>

#include <nlohmann/json.hpp>

#include <torch/cuda.h>
#include <torch/torch.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/safetensors.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/data/embedding_cache.h"
#include "memoryvam/data/window_sampler.h"
#include "memoryvam/memory/memory_config.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/train/autoencoder_trainer.h"
#include "memoryvam/train/embed.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/stage2.h"
#include "memoryvam/dist/process_group.h"
#include "support/fixture.h"
#include "support/ranks.h"
#include "train/synthetic_data.h"

namespace mvam::train {
namespace {

/// One dataset folder shared by the tests of this file: two tasks, 3 demos each, 16 frames, embedded.
class TrainStages : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new mvam::test::TempDir();
    files_ = {dir_->file("slide_right.hdf5"), dir_->file("slide_down.hdf5")};
    mvam::test::write_synthetic_dataset(files_[0], 0, 3, 16);
    mvam::test::write_synthetic_dataset(files_[1], 1, 3, 16);
    for (const auto& f : files_) embed_dataset(cfg(), f);
    RunBudget b;
    ae_ = run_autoencoder_training(cfg(), files_, dir_->file("ae"), b).weights_path;
  }
  static void TearDownTestSuite() { delete dir_; }
  static core::Config cfg() { return core::Config::load_preset("tiny"); }

  static mvam::test::TempDir* dir_;
  static std::vector<std::string> files_;
  static std::string ae_;
};
mvam::test::TempDir* TrainStages::dir_ = nullptr;
std::vector<std::string> TrainStages::files_;
std::string TrainStages::ae_;

TEST_F(TrainStages, EmbeddingCacheHoldsTheEncoderOutputPerFrame) {
  auto cache = data::read_embedding_cache(data::embedding_cache_path(files_[0]));
  ASSERT_EQ(cache.demos.size(), 3u);
  auto enc = backbone::make_frame_encoder(cfg());
  EXPECT_EQ(cache.encoder, enc->name());
  auto ep = data::read_dataset(files_[0])[1];
  const at::Tensor& e = cache.demos.at("demo_1");
  ASSERT_EQ(e.sizes(), (at::IntArrayRef{16, 512}));
  EXPECT_TRUE(mvam::test::all_close(e[7], enc->encode(ep.agentview_rgb.narrow(0, 7, 1))[0], 1e-6));
  // A cache from another encoder is refused with the fix.
  EXPECT_THROW(data::read_embedding_cache(data::embedding_cache_path(files_[0]), "clip:vit-b/32"), mvam::Error);
}

TEST_F(TrainStages, AutoencoderTrainedAndSaved) {
  backbone::ImageAutoencoder ae(backbone::ImageAutoencoderOptions::from(cfg()));
  core::load_module(*ae, ae_);
  EXPECT_NE(ae->latent_scale(), 1.0);  // calibrated
  auto m = core::read_safetensors(ae_).metadata;
  EXPECT_EQ(m.at("steps"), "20");
}

TEST_F(TrainStages, WindowBatchHasTheDocumentedShapes) {
  core::seed_everything(0);
  Stage1Model model(cfg());
  core::load_module(*model->autoencoder, ae_);
  TrainingData data = TrainingData::load(files_, {}, &model->autoencoder);
  ASSERT_EQ(data.episodes().size(), 6u);
  EXPECT_EQ(data.instructions(), (std::vector<std::string>{"move the block down", "move the block to the right"}));
  data::WindowSampler s(data.lengths(), window_options(*model, 1, 0));
  auto w = s.sample(0, 3);
  w[0] = data::make_window(0, 16, 15, s.options());  // last frame: complete, future past the end
  WindowBatch b = data.batch(w, model->memory_config.history, /*action_horizon=*/8, /*w_eos=*/10);
  EXPECT_EQ(b.context.sizes(), (at::IntArrayRef{3, 2, 4, 8, 8}));
  EXPECT_EQ(b.future.sizes(), (at::IntArrayRef{3, 2, 4, 8, 8}));
  EXPECT_EQ(b.history.embeddings.size(1), 64);  // tiny t_max
  EXPECT_EQ(b.history.mask[0].sum().item<int64_t>(), 16);  // frames 0..15
  EXPECT_EQ(b.complete[0].item<float>(), 1.0f);
  EXPECT_FALSE(b.future_valid[0].any().item<bool>());
  EXPECT_EQ(b.actions.sizes(), (at::IntArrayRef{3, 8, 7}));
  EXPECT_TRUE(torch::equal(b.actions[0][7], data.episodes()[0].actions[15]));  // last action repeated
  EXPECT_EQ(b.proprio.sizes(), (at::IntArrayRef{3, 8}));
  // The latents are the autoencoder's of the episode's frames.
  EXPECT_TRUE(torch::equal(b.context[0][1], data.episodes()[0].latents[15]));
}

TEST_F(TrainStages, Stage1MemoryParametersGetTenTimesTheLearningRate) {
  core::seed_everything(0);
  Stage1Model model(cfg());
  auto groups = group_parameters(*model, model->group_rules(10.0));
  ASSERT_EQ(groups.size(), 2u);
  bool saw_recap = false, saw_kv = false, saw_gate = false, saw_recon = false;
  for (const auto& n : groups[1].param_names) {
    saw_recap |= n.rfind("recap.", 0) == 0;
    saw_recon |= n.rfind("recon.", 0) == 0;
    saw_gate |= n.rfind("cue_gate.", 0) == 0;
    saw_kv |= n.find("to_k_mem") != std::string::npos;
    EXPECT_EQ(n.rfind("autoencoder.", 0), std::string::npos) << n;
  }
  EXPECT_TRUE(saw_recap && saw_recon && saw_gate && saw_kv);
  for (const auto& n : groups[0].param_names) {
    EXPECT_EQ(n.find("_mem"), std::string::npos) << n << " belongs in the memory group";
    EXPECT_NE(n.rfind("backbone.", 0), std::string::npos) << n;
  }
  OptimizerOptions o;
  o.lr(2e-4);
  GroupedOptimizer opt(groups, o);
  EXPECT_DOUBLE_EQ(opt.lr("memory"), 2e-3);
  EXPECT_FALSE(model->autoencoder->parameters()[0].requires_grad());
}

// history.time_stretch_max: the batch's histories are the recorded ones replayed slower; the rest is unchanged.
TEST_F(TrainStages, StretchedWindowsLengthenOnlyTheHistory) {
  TrainingDataOptions dopt;
  dopt.encoder_name = backbone::make_frame_encoder(cfg())->name();
  const TrainingData data = TrainingData::load(files_, dopt, nullptr);
  const memory::HistoryOptions h = memory::MemoryConfig::from(cfg()).history;
  data::Window w = data::make_window(0, data.lengths()[0], 5, data::WindowOptions());
  const WindowBatch plain = data.batch({w}, h, 8, 10);
  w.history_stretch = 2.0;
  const WindowBatch slow = data.batch({w}, h, 8, 10);
  EXPECT_EQ(plain.history.mask.sum().item<int64_t>(), 6);
  EXPECT_EQ(slow.history.mask.sum().item<int64_t>(), 12);
  EXPECT_TRUE(torch::equal(slow.actions, plain.actions));
  EXPECT_TRUE(torch::equal(slow.complete, plain.complete));
}

// recon.ahead = K: the batch carries x_t and x_{t+K} (the last frame past the end), Stage 1 adds λ·L_ahead and trains
// the look-ahead decoder in the memory group, and Stage 2 warm-starts it and trains it on.
TEST_F(TrainStages, LookAheadLossReadsTheFrameKStepsPastTheHistory) {
  core::Config c = cfg();
  c.set("recon.ahead=3");
  c.set("recon.ahead_lambda=0.5");
  core::seed_everything(0);
  Stage1Model model(c);
  ASSERT_TRUE(model->ahead);
  core::load_module(*model->autoencoder, ae_);
  TrainingDataOptions dopt;
  dopt.encoder_name = backbone::make_frame_encoder(c)->name();
  TrainingData data = TrainingData::load(files_, dopt, &model->autoencoder);
  const data::WindowOptions wo = window_options(*model, 1, 0);
  const std::vector<data::Window> w = {data::make_window(0, 16, 5, wo), data::make_window(1, 16, 14, wo)};
  const WindowBatch plain = data.batch(w, model->memory_config.history, 0, 10);
  EXPECT_FALSE(plain.ahead_from.defined());
  const WindowBatch b = data.batch(w, model->memory_config.history, 0, 10, 3);
  const auto& e0 = data.episodes()[0].embeddings;
  const auto& e1 = data.episodes()[1].embeddings;
  EXPECT_TRUE(torch::equal(b.ahead_from[0], e0[5]));
  EXPECT_TRUE(torch::equal(b.ahead_to[0], e0[8]));
  EXPECT_TRUE(torch::equal(b.ahead_from[1], e1[14]));
  EXPECT_TRUE(torch::equal(b.ahead_to[1], e1[15]));  // past the end: the last frame

  const Stage1Options so = Stage1Options::from(c);
  auto text = model->text_encoder->encode(data.instructions()).index_select(b.instruction_ids);
  torch::manual_seed(7);
  const Stage1Loss l = stage1_loss(*model, b, text, so, 3);
  ASSERT_TRUE(l.ahead.defined());
  EXPECT_GT(l.ahead.item<double>(), 0.0);
  const double sum = l.video.item<double>() + so.lambda_recon * l.recon.item<double>() +
                     so.lambda_eos * l.eos.item<double>() + 0.5 * l.ahead.item<double>();
  EXPECT_NEAR(l.loss.item<double>(), sum, 1e-4 * std::abs(sum));
  EXPECT_THROW(stage1_loss(*model, plain, text, so, 3), Error);  // asked for, but not in the batch
  const auto groups = group_parameters(*model, model->group_rules(10.0));
  EXPECT_TRUE(std::any_of(groups[1].param_names.begin(), groups[1].param_names.end(),
                          [](const std::string& n) { return n.rfind("ahead.", 0) == 0; }));

  // Stage 2 (two steps from a two-step Stage 1): the decoder comes from Stage 1 and trains on, logged as "ahead".
  c.set("stage1.memoryless_steps=0");
  c.set("stage1.max_steps=2");
  c.set("stage2.max_steps=2");
  mvam::test::TempDir out;
  RunBudget budget;
  run_stage1(c, files_, ae_, out.path() + "/s1", budget);
  const auto s1 = core::read_safetensors(resolve_stage1_checkpoint(out.path() + "/s1", c));
  const auto r = run_stage2(c, files_, resolve_stage1_checkpoint(out.path() + "/s1", c), out.path() + "/s2", budget);
  const auto s2 = core::read_safetensors(r.last_checkpoint);
  const std::string key = "model/ahead.out_proj.weight";
  ASSERT_TRUE(s1.tensors.count(key) && s2.tensors.count(key));
  EXPECT_FALSE(torch::equal(s1.tensors.at(key), s2.tensors.at(key)));  // trained in Stage 2
  std::ifstream metrics(out.path() + "/s2/metrics.jsonl");
  std::string line;
  ASSERT_TRUE(std::getline(metrics, line));
  EXPECT_TRUE(nlohmann::json::parse(line).contains("ahead")) << line;
}

TEST_F(TrainStages, Stage1LossDecreasesWhenOverfittingOneBatch) {
  core::seed_everything(1);
  Stage1Model model(cfg());
  core::load_module(*model->autoencoder, ae_);
  TrainingData data = TrainingData::load(files_, {}, &model->autoencoder);
  data::WindowSampler s(data.lengths(), window_options(*model, 1, 0));
  WindowBatch b = data.batch(s.sample(0, 4), model->memory_config.history, 0, 10);
  auto text = model->text_encoder->encode(data.instructions()).index_select(b.instruction_ids);
  Stage1Options so = Stage1Options::from(cfg());
  so.sigma_clip = 0.0;
  OptimizerOptions oo;
  oo.lr(2e-3).weight_decay(0.0);
  GroupedOptimizer opt(group_parameters(*model, model->group_rules(1.0)), oo);
  std::vector<double> video, recon, eos;
  for (int i = 0; i < 60; ++i) {
    torch::manual_seed(7);  // the same diffusion noise every step: a fixed objective
    Stage1Loss l = stage1_loss(*model, b, text, so, /*seed=*/3);
    opt.zero_grad();
    l.loss.backward();
    opt.step(i);
    video.push_back(l.video.item<double>());
    recon.push_back(l.recon.item<double>());
    eos.push_back(l.eos.item<double>());
  }
  EXPECT_LT(video.back(), 0.5 * video.front()) << video.front() << " -> " << video.back();
  EXPECT_LT(recon.back(), 0.5 * recon.front()) << recon.front() << " -> " << recon.back();
  EXPECT_LT(eos.back(), 0.5 * eos.front()) << eos.front() << " -> " << eos.back();
}

// The paper's Stage 1 table: η_video = 5e-6, η_mem = 5e-5, S_base = 270k of S_1 = 500k, attention layers only.
TEST(Stage1Options, PaperPresetFollowsThePapersTable) {
  const Stage1Options paper = Stage1Options::from(core::Config::load_preset("paper"));
  EXPECT_DOUBLE_EQ(paper.optimizer.lr(), 5e-6);
  EXPECT_DOUBLE_EQ(paper.optimizer.lr() * paper.memory_lr_mult, 5e-5);
  EXPECT_EQ(paper.memoryless_steps, 270000);
  EXPECT_EQ(paper.memoryless_steps + paper.max_steps, 500000);
  EXPECT_EQ(paper.trainable, Stage1Trainable::kAttention);
  // tiny and small train every weight: their backbones start from scratch.
  for (const char* preset : {"tiny", "small"})
    EXPECT_EQ(Stage1Options::from(core::Config::load_preset(preset)).trainable, Stage1Trainable::kAll) << preset;
  core::Config bad = core::Config::load_preset("tiny");
  bad.set("stage1.trainable=\"attn\"");
  try {
    Stage1Options::from(bad);
    ADD_FAILURE() << "stage1.trainable = \"attn\" was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "stage1.trainable = 'attn': use \"all\" or \"attention\"");
  }
}

// stage1.trainable = "attention": one step moves the backbone's attention projections and the memory, and leaves every
// other backbone weight bit-identical (outside autograd). "all" moves those too.
TEST_F(TrainStages, Stage1AttentionOnlyTrainsTheAttentionLayersAndTheMemory) {
  // The attention projections by name, independently of the module walk in attention_parameter_names().
  auto is_attention = [](const std::string& n) {
    if (n.rfind("backbone.", 0) != 0 || n.find("_mem.") != std::string::npos) return false;
    for (const char* a : {".spatial_attn.", ".temporal_attn.", ".cross_attn.", ".self_attn."})
      if (n.find(a) != std::string::npos) return true;
    return false;
  };
  for (const std::string kind : {"unet", "dit"}) {
    for (const std::string trainable : {"attention", "all"}) {
      SCOPED_TRACE(kind + " / " + trainable);
      core::Config c = cfg();
      c.set("run.backbone=\"" + kind + "\"");
      c.set("stage1.trainable=\"" + trainable + "\"");
      const Stage1Options so = Stage1Options::from(c);
      core::seed_everything(2);
      Stage1Model model(c);
      core::load_module(*model->autoencoder, ae_);
      // A pretrained backbone stands in: from scratch, the zero-initialised output layers (DiT final_proj and adaLN)
      // would pass the frozen-around attention no gradient at all.
      {
        torch::NoGradGuard no_grad;
        for (auto& p : model->backbone->module()->parameters()) p.add_(torch::randn_like(p) * 0.05);
      }
      const auto memory_names = model->backbone->memory_parameter_names();
      auto is_memory = [&](const std::string& n) {
        for (const char* m : {"recap.", "recon.", "cue_gate."})
          if (n.rfind(m, 0) == 0) return true;
        return n.rfind("backbone.", 0) == 0 &&
               std::find(memory_names.begin(), memory_names.end(), n.substr(9)) != memory_names.end();
      };
      std::vector<std::string> expected_attention;
      std::map<std::string, at::Tensor> before;
      for (const auto& p : model->named_parameters()) {
        before[p.key()] = p.value().detach().clone();
        if (is_attention(p.key())) expected_attention.push_back(p.key());
      }
      EXPECT_EQ(model->attention_parameter_names(), expected_attention);
      ASSERT_FALSE(expected_attention.empty());
      auto groups = group_parameters(*model, model->group_rules(so.memory_lr_mult, so.trainable));
      ASSERT_EQ(groups.size(), 2u);
      if (trainable == "attention") EXPECT_EQ(groups[0].param_names, expected_attention);
      TrainingData data = TrainingData::load(files_, {}, &model->autoencoder);
      data::WindowSampler sampler(data.lengths(), window_options(*model, 1, 0));
      WindowBatch b = data.batch(sampler.sample(0, 4), model->memory_config.history, 0, 10);
      auto text = model->text_encoder->encode(data.instructions()).index_select(b.instruction_ids);
      OptimizerOptions oo;
      oo.lr(1e-3).weight_decay(0.0).warmup_steps(0);
      GroupedOptimizer opt(groups, oo);
      Stage1Loss l = stage1_loss(*model, b, text, so, /*seed=*/3);
      opt.zero_grad();
      l.loss.backward();
      opt.step(0);
      int64_t frozen = 0, moved_other = 0;
      bool moved_memory = false;
      for (const auto& p : model->named_parameters()) {
        const std::string& n = p.key();
        const bool same = torch::equal(p.value(), before.at(n));
        if (n.rfind("autoencoder.", 0) == 0) {
          EXPECT_TRUE(same) << n;
        } else if (is_memory(n)) {
          moved_memory |= !same;
        } else if (is_attention(n)) {
          // Weights (biases may get an exactly zero gradient: softmax ignores a key bias).
          if (p.value().dim() >= 2) EXPECT_FALSE(same) << n << " is an attention weight and did not move";
        } else if (trainable == "attention") {
          EXPECT_TRUE(same) << n << " is not an attention weight and moved";
          EXPECT_FALSE(p.value().requires_grad()) << n;
          ++frozen;
        } else {
          moved_other += !same;
        }
      }
      EXPECT_TRUE(moved_memory);
      if (trainable == "attention") EXPECT_GT(frozen, 0);
      else EXPECT_GT(moved_other, 0);
    }
  }
}

TEST_F(TrainStages, Stage1ResumesToTheSameLossAfterAKill) {
  core::Config c = cfg();
  Stage1Options so = Stage1Options::from(c);
  auto run = [&](const std::string& dir, int64_t kill_after) {
    core::seed_everything(5);
    Stage1Model m(c);
    core::load_module(*m->autoencoder, ae_);
    TrainingData data = TrainingData::load(files_, {}, &m->autoencoder);
    Stage1Task task(m, data, so, 5);
    TrainerOptions t;
    t.run_dir = dir;
    t.max_steps = 6;
    t.checkpoint_every = 2;
    t.optimizer = so.optimizer;
    if (kill_after > 0)
      t.on_step = [kill_after](int64_t s) {
        if (s == kill_after) throw std::runtime_error("kill");
      };
    return run_training(task, t, c);
  };
  auto full = run(dir_->file("s1_full"), 0);
  EXPECT_THROW(run(dir_->file("s1_killed"), 3), std::runtime_error);
  auto rest = run(dir_->file("s1_killed"), 0);
  ASSERT_EQ(rest.start_step, 2);
  ASSERT_EQ(rest.losses.size(), 4u);
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(rest.losses[i], full.losses[2 + i]) << "step " << 3 + i;
}

TEST_F(TrainStages, Stage1WarmStartsTheMemoryModelFromTheMemorylessRun) {
  const std::string out = dir_->file("s1");
  Stage1Result r = run_stage1(cfg(), files_, ae_, out, {});
  ASSERT_FALSE(r.memoryless_checkpoint.empty());
  EXPECT_EQ(core::read_checkpoint_info(r.memoryless_checkpoint).step, 4);
  EXPECT_EQ(core::read_checkpoint_info(r.final_checkpoint).step, 4);
  EXPECT_EQ(r.memory.start_step, 0);
  // The memoryless run has no memory weights; the memory run has all of them.
  auto a = core::read_safetensors(r.memoryless_checkpoint).tensors;
  auto b = core::read_safetensors(r.final_checkpoint).tensors;
  EXPECT_EQ(a.count("model/recap.latents"), 0u);
  EXPECT_EQ(b.count("model/recap.latents"), 1u);
  // The recap standardises its input (tiny preset) with the training set's per-dimension statistics.
  const at::Tensor x = TrainingData::load(files_, {}, nullptr).all_embeddings();
  EXPECT_TRUE(mvam::test::all_close(b.at("model/recap.input_mean"), x.mean(0), 1e-5));
  EXPECT_TRUE(mvam::test::all_close(b.at("model/recap.input_std"), x.std(0, /*unbiased=*/false), 1e-5));
  // Re-running is a no-op resume of the finished phases.
  Stage1Result again = run_stage1(cfg(), files_, ae_, out, {});
  EXPECT_EQ(again.memory.start_step, 4);
  EXPECT_TRUE(again.memory.losses.empty());

  // The warm start itself: memoryless weights loaded, memory K/V copied from the text K/V.
  core::seed_everything(9);
  Stage1Model m(cfg());
  WarmStartReport ws = warm_start(*m, r.memoryless_checkpoint);
  m->backbone->init_memory_from_text();
  EXPECT_FALSE(ws.initialised.empty());
  for (const auto& n : ws.initialised)
    EXPECT_TRUE(n.rfind("recap.", 0) == 0 || n.rfind("recon.", 0) == 0 || n.rfind("cue_gate.", 0) == 0 ||
                n.find("_mem") != std::string::npos)
        << n << " should have come from the memoryless checkpoint";
  auto state = core::module_state(*m);
  for (const auto& [k, v] : state)
    if (k.find("to_k_mem") != std::string::npos) {
      std::string text_key = k;
      text_key.replace(text_key.find("to_k_mem"), 8, "to_k");
      ASSERT_TRUE(state.count(text_key)) << text_key;
      const at::Tensor& text = state.at(text_key);
      const int64_t cols = std::min(v.size(1), text.size(1));  // the first min(d, D_text) columns are copied
      EXPECT_TRUE(torch::equal(v.narrow(1, 0, cols), text.narrow(1, 0, cols))) << k;
    }
}

TEST_F(TrainStages, Stage2FreezesTheBackboneAndServesAPolicy) {
  const std::string s1 = dir_->file("s1_for_s2");
  Stage1Result r1 = run_stage1(cfg(), files_, ae_, s1, {});
  const std::string ckpt = resolve_stage1_checkpoint(s1, cfg());
  EXPECT_EQ(ckpt, r1.final_checkpoint);
  const std::string out = dir_->file("s2");
  TrainSummary s = run_stage2(cfg(), files_, ckpt, out, {});
  EXPECT_EQ(s.end_step, 4);
  auto before = core::read_safetensors(ckpt).tensors;
  auto after = core::read_safetensors(s.last_checkpoint).tensors;
  // Frozen: every backbone weight except the Pathway 1 projections, and the autoencoder, are bit-identical.
  int frozen = 0, moved_mem = 0;
  for (const auto& [k, v] : before) {
    if (k.rfind("model/backbone.", 0) != 0 && k.rfind("model/autoencoder.", 0) != 0) continue;
    ASSERT_TRUE(after.count(k)) << k;
    if (k.find("_mem") != std::string::npos) {
      moved_mem += !torch::equal(v, after.at(k));
    } else {
      EXPECT_TRUE(torch::equal(v, after.at(k))) << k << " changed in Stage 2";
      ++frozen;
    }
  }
  EXPECT_GT(frozen, 10);
  EXPECT_GT(moved_mem, 0);
  // The recap kept training, on Stage 1's input statistics.
  EXPECT_FALSE(torch::equal(before.at("model/recap.latents"), after.at("model/recap.latents")));
  EXPECT_TRUE(torch::equal(before.at("model/recap.input_std"), after.at("model/recap.input_std")));
  // Normalisation statistics of the dataset are in the checkpoint.
  TrainingData data = TrainingData::load(files_, {}, nullptr);
  auto stats = policy::NormStats::from_data(data.all_actions());
  EXPECT_TRUE(mvam::test::all_close(after.at("model/normalizer.action_mean"), stats.mean, 1e-6));
  // The checkpoint is a policy: it loads, knows the vocabulary and acts.
  policy::Policy p = policy::Policy::load(s.last_checkpoint);
  EXPECT_EQ(p.processor().instructions(), data.instructions());
  p.reset();
  policy::PolicyObservation obs;
  obs.agentview_rgb = data::read_dataset(files_[0])[0].agentview_rgb[0];
  obs.proprio = data.episodes()[0].proprio[0];
  auto a = p.infer(obs, "move the block down");
  EXPECT_EQ(a.actions.sizes(), (at::IntArrayRef{8, 7}));
  EXPECT_THROW(p.infer(obs, "juggle"), mvam::Error);
}

// The stages on run.device: every device this machine has trains like the CPU from the same draws (they are made on
// the CPU generator and moved), and the checkpoint it writes serves on the CPU and on that device. Without CUDA
// only the CPU runs, which checks the test's own plumbing; scripts/gpu_check.sh runs the rest where CUDA exists.
// Tolerance: a GPU's convolutions may use TF32 (cuDNN's default), so 4 + 4 steps agree to about 1e-3.
TEST_F(TrainStages, StagesTrainOnTheRunDeviceLikeOnTheCpu) {
  std::vector<std::string> devices{"cpu"};
  if (torch::cuda::is_available()) devices.push_back("cuda");
  auto expect_close = [](const std::vector<double>& got, const std::vector<double>& want, const char* what) {
    ASSERT_EQ(got.size(), want.size()) << what;
    for (size_t i = 0; i < got.size(); ++i)
      EXPECT_NEAR(got[i], want[i], 1e-2 * std::max(1.0, std::abs(want[i]))) << what << " step " << i + 1;
  };
  const data::Episode demo = data::read_dataset(files_[0])[0];
  const at::Tensor proprio = torch::cat({demo.ee_pos[0], demo.ee_ori[0], demo.gripper_states[0]});
  for (const std::string bb : {"unet", "dit"}) {
    Stage1Result ref1;
    TrainSummary ref2;
    at::Tensor ref_actions;
    for (const std::string& device : devices) {
      SCOPED_TRACE(bb + " on " + device);
      core::Config c = cfg();
      c.set("run.backbone=\"" + bb + "\"");
      c.set("run.device=\"" + device + "\"");
      const std::string s1_dir = dir_->file("device_s1_" + bb + "_" + device);
      const Stage1Result s1 = run_stage1(c, files_, ae_, s1_dir, {});
      const TrainSummary s2 =
          run_stage2(c, files_, resolve_stage1_checkpoint(s1_dir, c), dir_->file("device_s2_" + bb + "_" + device), {});
      if (device == "cpu") {
        ref1 = s1;
        ref2 = s2;
      }
      expect_close(s1.memoryless.losses, ref1.memoryless.losses, "stage 1 memoryless");
      expect_close(s1.memory.losses, ref1.memory.losses, "stage 1 memory");
      expect_close(s2.losses, ref2.losses, "stage 2");
      // A run stopped after its first step resumes on the device (optimizer moments included) to the same losses.
      const std::string s2_stop = dir_->file("device_s2_stop_" + bb + "_" + device);
      core::request_stop_for_test(SIGTERM);
      EXPECT_THROW(run_stage2(c, files_, resolve_stage1_checkpoint(s1_dir, c), s2_stop, {}), core::Interrupted);
      core::request_stop_for_test(0);
      const TrainSummary rest = run_stage2(c, files_, resolve_stage1_checkpoint(s1_dir, c), s2_stop, {});
      ASSERT_EQ(rest.start_step, 1);
      ASSERT_EQ(rest.losses.size() + 1, s2.losses.size());
      for (size_t i = 0; i < rest.losses.size(); ++i)
        EXPECT_NEAR(rest.losses[i], s2.losses[i + 1], 1e-5 * std::max(1.0, std::abs(s2.losses[i + 1])))
            << "resumed stage 2 step " << i + 2;
      // The checkpoint written on the device runs on the CPU (the default) and on the device, alike.
      std::vector<at::Tensor> actions;
      for (const std::string& serve_on : {std::string("cpu"), device}) {
        policy::Policy p = policy::Policy::load(s2.last_checkpoint, {"run.device=\"" + serve_on + "\""});
        EXPECT_EQ(p.model()->device().type(), c10::Device(serve_on).type());
        p.reset();
        actions.push_back(p.infer({demo.agentview_rgb[0], proprio}, demo.instruction).actions);
      }
      if (device == "cpu") ref_actions = actions[0];
      EXPECT_TRUE(mvam::test::all_close(actions[1], actions[0], 1e-3, 1e-3));
      EXPECT_TRUE(mvam::test::all_close(actions[0], ref_actions, 5e-2, 5e-2));
    }
  }
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device here: the GPU half runs under scripts/gpu_check.sh";
  // bf16 autocast with float32 master weights: the same first steps, to bf16's precision.
  core::Config c = cfg();
  c.set("run.device=\"cuda\"");
  c.set("train.precision=\"bf16\"");
  const Stage1Result bf16 = run_stage1(c, files_, ae_, dir_->file("device_s1_bf16"), {});
  core::Config f = cfg();
  f.set("run.device=\"cuda\"");
  const Stage1Result fp32 = run_stage1(f, files_, ae_, dir_->file("device_s1_fp32"), {});
  ASSERT_FALSE(bf16.memoryless.losses.empty());
  for (size_t i = 0; i < bf16.memoryless.losses.size(); ++i) EXPECT_TRUE(std::isfinite(bf16.memoryless.losses[i]));
  EXPECT_NEAR(bf16.memoryless.losses[0], fp32.memoryless.losses[0], 5e-2 * std::abs(fp32.memoryless.losses[0]));
}

TEST(ResolveStage1Checkpoint, HistoryAgnosticBackbonesStartFromTheMemorylessRun) {
  const auto dir = std::filesystem::temp_directory_path() / "mvam_resolve_stage1_test";
  std::filesystem::remove_all(dir);
  for (const char* phase : {"memoryless", "memory"}) {
    std::filesystem::create_directories(dir / phase / "checkpoints");
    std::ofstream(dir / phase / "checkpoints" / "step_00000004.safetensors") << "x";
  }
  const std::map<std::string, std::string> expected = {
      {"none", "memoryless"}, {"pathway2", "memoryless"}, {"pathway1", "memory"}, {"full", "memory"}};
  for (const auto& [variant, phase] : expected) {
    core::Config c = core::Config::load_preset("tiny");
    c.set("run.variant=\"" + variant + "\"");
    EXPECT_EQ(resolve_stage1_checkpoint(dir.string(), c),
              (dir / phase / "checkpoints" / "step_00000004.safetensors").string())
        << variant;
  }
  std::filesystem::remove_all(dir);
}

TEST_F(TrainStages, Stage2NoneVariantTrainsWithoutMemory) {
  core::Config c = cfg();
  c.set("run.variant=\"none\"");
  const std::string s1 = dir_->file("s1_none");
  Stage1Result r1 = run_stage1(c, files_, ae_, s1, {});
  EXPECT_TRUE(r1.memory.losses.empty());
  const std::string ckpt = resolve_stage1_checkpoint(s1, c);
  TrainSummary s = run_stage2(c, files_, ckpt, dir_->file("s2_none"), {});
  EXPECT_EQ(s.end_step, 4);
  EXPECT_EQ(core::read_safetensors(s.last_checkpoint).tensors.count("model/recap.latents"), 0u);
}

TEST_F(TrainStages, Stage2FromAMemorylessStage1TakesTheInputStatisticsFromItsData) {
  core::Config none = cfg();
  none.set("run.variant=\"none\"");
  const std::string s1 = dir_->file("s1_none_for_full");
  run_stage1(none, files_, ae_, s1, {});
  TrainSummary s = run_stage2(cfg(), files_, resolve_stage1_checkpoint(s1, none), dir_->file("s2_full_from_none"), {});
  const auto after = core::read_safetensors(s.last_checkpoint).tensors;
  const at::Tensor x = TrainingData::load(files_, {}, nullptr).all_embeddings();
  EXPECT_TRUE(mvam::test::all_close(after.at("model/recap.input_mean"), x.mean(0), 1e-5));
}

TEST_F(TrainStages, Stage2RefusesARecapTrainedWithTheOtherInputScaling) {
  const std::string s1 = dir_->file("s1_standardized");
  run_stage1(cfg(), files_, ae_, s1, {});
  core::Config plain = cfg();
  plain.set("recap.standardize_input=false");
  try {
    run_stage2(plain, files_, resolve_stage1_checkpoint(s1, plain), dir_->file("s2_plain"), {});
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("recap.standardize_input = true"), std::string::npos) << e.what();
  }
  const std::string s1_plain = dir_->file("s1_plain");
  run_stage1(plain, files_, ae_, s1_plain, {});
  EXPECT_THROW(run_stage2(cfg(), files_, resolve_stage1_checkpoint(s1_plain, cfg()), dir_->file("s2_std"), {}), Error);
}

TEST_F(TrainStages, Stage2KeepsTheChangeSumItsStage1TrainedWith) {
  core::Config summing = cfg();
  summing.set("recap.change_sum=true");
  const std::string s1 = dir_->file("s1_change_sum");
  run_stage1(summing, files_, ae_, s1, {});
  try {
    run_stage2(cfg(), files_, resolve_stage1_checkpoint(s1, cfg()), dir_->file("s2_no_change_sum"), {});
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("recap.change_sum = true"), std::string::npos) << e.what();
  }
  // With the same setting Stage 2 trains the sum on: its output projection leaves zero.
  TrainSummary s = run_stage2(summing, files_, resolve_stage1_checkpoint(s1, summing), dir_->file("s2_change_sum"), {});
  const auto after = core::read_safetensors(s.last_checkpoint).tensors;
  EXPECT_GT(after.at("model/recap.change_out.weight").abs().max().item<double>(), 0.0);
  const std::string s1_plain = dir_->file("s1_no_change_sum");
  run_stage1(cfg(), files_, ae_, s1_plain, {});
  EXPECT_THROW(run_stage2(summing, files_, resolve_stage1_checkpoint(s1_plain, summing), dir_->file("s2_added"), {}),
               Error);
}

// The same check covers every optional recap tensor: the learned temporal table too, and a memoryless variant given
// a memory checkpoint, whose recap it would silently drop.
TEST_F(TrainStages, Stage2RefusesARecapTrainedWithAnotherTemporalEncodingOrDroppedByItsVariant) {
  core::Config learned = cfg();
  learned.set("recap.temporal_pe=\"learned\"");
  const std::string s1 = dir_->file("s1_learned_pe");
  run_stage1(learned, files_, ae_, s1, {});
  const std::string memory_ckpt = resolve_stage1_checkpoint(s1, learned);
  auto message = [&](const core::Config& c, const std::string& out) {
    try {
      run_stage2(c, files_, memory_ckpt, dir_->file(out), {});
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string pe = message(cfg(), "s2_sinusoidal");
  EXPECT_NE(pe.find("recap.temporal_pe = \"learned\"; set the same value for Stage 2"), std::string::npos) << pe;
  core::Config none = learned;
  none.set("run.variant=\"none\"");
  const std::string dropped = message(none, "s2_none_from_memory");
  EXPECT_NE(dropped.find("has memory this variant would ignore"), std::string::npos) << dropped;
  EXPECT_FALSE(std::filesystem::exists(dir_->file("s2_sinusoidal")));
}

// A checkpoint's metadata says which phase wrote it: the autoencoder run's checkpoint is refused as a Stage 1
// start and as a policy, naming what it is (it used to train Stage 2 on a random backbone, "0 tensors loaded").
TEST_F(TrainStages, WrongPhaseCheckpointsAreRefusedByTheirMetadata) {
  const auto ae_ckpt = latest_checkpoint(dir_->file("ae"));
  ASSERT_TRUE(ae_ckpt.has_value());
  auto message = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string s2 = message([&] { run_stage2(cfg(), files_, *ae_ckpt, dir_->file("s2_from_ae"), {}); });
  EXPECT_NE(s2.find("its metadata says the 'autoencoder' run wrote it, but train stage2 --stage1 needs a stage1 "
                    "checkpoint"), std::string::npos) << s2;
  EXPECT_FALSE(std::filesystem::exists(dir_->file("s2_from_ae")));
  const std::string pol = message([&] { policy::Policy::load(*ae_ckpt); });
  EXPECT_NE(pol.find("needs a stage2 checkpoint"), std::string::npos) << pol;
}

// Kill-and-resume beyond Stage 1: a stop signal during the first step keeps step 1; rerunning the same command
// resumes there and every later loss equals the uninterrupted run's, bit for bit (autoencoder and Stage 2).
TEST_F(TrainStages, AutoencoderAndStage2ResumeBitExactlyAfterAStopSignal) {
  auto stopped_then_resumed = [](const std::function<TrainSummary()>& run) {
    core::request_stop_for_test(SIGTERM);
    EXPECT_THROW(run(), core::Interrupted);
    core::request_stop_for_test(0);
    return run();
  };
  RunBudget b;
  const auto ae_full = run_autoencoder_training(cfg(), files_, dir_->file("ae_full"), b).summary;
  const auto ae_rest =
      stopped_then_resumed([&] { return run_autoencoder_training(cfg(), files_, dir_->file("ae_stop"), b).summary; });
  ASSERT_EQ(ae_rest.start_step, 1);
  ASSERT_EQ(ae_rest.losses.size() + 1, ae_full.losses.size());
  for (size_t i = 0; i < ae_rest.losses.size(); ++i)
    EXPECT_EQ(ae_rest.losses[i], ae_full.losses[i + 1]) << "autoencoder step " << i + 2;

  const std::string s1 = dir_->file("s1_for_resume");
  run_stage1(cfg(), files_, ae_, s1, {});
  const std::string ckpt = resolve_stage1_checkpoint(s1, cfg());
  const auto s2_full = run_stage2(cfg(), files_, ckpt, dir_->file("s2_full"), {});
  const auto s2_rest = stopped_then_resumed([&] { return run_stage2(cfg(), files_, ckpt, dir_->file("s2_stop"), {}); });
  ASSERT_EQ(s2_rest.start_step, 1);
  ASSERT_EQ(s2_rest.losses.size() + 1, s2_full.losses.size());
  for (size_t i = 0; i < s2_rest.losses.size(); ++i)
    EXPECT_EQ(s2_rest.losses[i], s2_full.losses[i + 1]) << "stage 2 step " << i + 2;
}

// The pipeline loads its data once: Stage 1 and Stage 2 on preloaded data train exactly as from the files, and
// data without what a variant needs is refused.
TEST_F(TrainStages, StagesOnPreloadedDataMatchTheFileVersions) {
  backbone::ImageAutoencoder ae(backbone::ImageAutoencoderOptions::from(cfg()));
  core::load_module(*ae, ae_);
  ae->eval();
  TrainingDataOptions dopt;
  dopt.encoder_name = backbone::make_frame_encoder(cfg())->name();
  const TrainingData data = TrainingData::load(files_, dopt, &ae);
  const Stage1Result a = run_stage1(cfg(), files_, ae_, dir_->file("s1_files"), {});
  const Stage1Result b = run_stage1(cfg(), data, ae_, dir_->file("s1_data"), {});
  ASSERT_FALSE(a.memory.losses.empty());
  EXPECT_EQ(a.memory.losses, b.memory.losses);
  const std::string ckpt = resolve_stage1_checkpoint(dir_->file("s1_files"), cfg());
  const TrainSummary s = run_stage2(cfg(), files_, ckpt, dir_->file("s2_files"), {});
  const TrainSummary t = run_stage2(cfg(), data, ckpt, dir_->file("s2_data"), {});
  ASSERT_FALSE(s.losses.empty());
  EXPECT_EQ(s.losses, t.losses);
  dopt.embeddings = false;
  const TrainingData no_history = TrainingData::load(files_, dopt, &ae);
  EXPECT_THROW(run_stage2(cfg(), no_history, ckpt, dir_->file("s2_refused"), {}), Error);
}

// The probe logs the sampled-action error on fixed windows with the step's metrics, and a probe interval that
// would never be logged is refused.
/// Max |a − b| over the model weights of two checkpoints (which must hold the same tensors).
double max_weight_diff(const std::string& a, const std::string& b) {
  const core::TensorFile fa = core::read_safetensors(a), fb = core::read_safetensors(b);
  double worst = 0;
  std::string where;
  size_t n = 0;
  for (const auto& [k, v] : fa.tensors) {
    if (k.rfind("model/", 0) != 0) continue;
    EXPECT_TRUE(fb.tensors.count(k)) << k;
    if (!fb.tensors.count(k)) continue;
    const double d = mvam::test::max_abs_diff(v, fb.tensors.at(k));
    if (d > worst) worst = d, where = k;
    ++n;
  }
  EXPECT_GT(n, 0u);
  std::printf("%s vs %s: largest difference %.3g in %s\n", a.c_str(), b.c_str(), worst, where.c_str());
  return worst;
}

// Data-parallel (dist/): two Gloo ranks of batch 2 end where one process of batch 4 ends, after Stage 1's two phases
// (4 memoryless steps, then 5 memory steps warm-started from them) and 5 Stage 2 steps of the full variant.
// Stage 1 runs at AdamW ε = 1e-6 instead of 1e-8: the UNet has weights whose gradient is zero but for rounding (the
// per-channel constants a GroupNorm takes out again: conv and time-embedding biases, the time MLP), and AdamW's
// m / (√v + ε) turns a rounding-level gradient into a step of up to ±lr whose sign follows the summation order; at
// ε = 1e-8 those weights ended up to 6.7e-4 apart (lr = 1e-3) while every logged loss agreed to 1e-7, at ε = 1e-6
// 7.3e-6. Stage 2 (which has no such weights) keeps ε = 1e-8: 6.9e-7.
TEST_F(TrainStages, DataParallelRanksEndWhereOneProcessWithTheirJointBatchEnds) {
  auto with_batch = [](int64_t b) {
    core::Config c = cfg();
    c.set("stage1.batch_size=" + std::to_string(b));
    c.set("stage2.batch_size=" + std::to_string(b));
    c.set("stage1.adam_eps=1e-6");
    return c;
  };
  RunBudget five;
  five.max_steps = 5;
  const std::string s1_one = dir_->file("dp_s1_one"), s1_two = dir_->file("dp_s1_two");
  const std::string s2_one = dir_->file("dp_s2_one"), s2_two = dir_->file("dp_s2_two");
  // Stage 2 of the none variant as well: its frozen features come from the feature cache each rank builds.
  auto none = [&](int64_t b) {
    core::Config c = with_batch(b);
    c.set("run.variant=\"none\"");
    return c;
  };
  const std::string s2n_one = dir_->file("dp_s2n_one"), s2n_two = dir_->file("dp_s2n_two");
  run_stage1(with_batch(4), files_, ae_, s1_one, five);
  const std::string stage1 = resolve_stage1_checkpoint(s1_one, cfg());
  const std::string stage1_none = resolve_stage1_checkpoint(s1_one, none(4));
  run_stage2(with_batch(4), files_, stage1, s2_one, five);
  run_stage2(none(4), files_, stage1_none, s2n_one, five);

  const auto codes = mvam::test::run_ranks(2, [&](int, const dist::World& w) {
    RunBudget b = five;
    b.group = dist::ProcessGroup::connect(w);
    run_stage1(with_batch(2), files_, ae_, s1_two, b);
    run_stage2(with_batch(2), files_, stage1, s2_two, b);  // from the one-process Stage 1, like the reference
    run_stage2(none(2), files_, stage1_none, s2n_two, b);
    return 0;
  });
  ASSERT_EQ(codes, (std::vector<int>{0, 0}));
  const double dn = max_weight_diff(*latest_checkpoint(s2n_one), *latest_checkpoint(s2n_two));
  std::printf("stage2 none (cached features): max weight difference %.3g\n", dn);
  EXPECT_LE(dn, 1e-5);
  for (const char* phase : {"memoryless", "memory"}) {
    const std::string one = *latest_checkpoint(s1_one + "/" + phase), two = *latest_checkpoint(s1_two + "/" + phase);
    EXPECT_EQ(core::read_checkpoint_info(one).step, core::read_checkpoint_info(two).step) << phase;
    const double d = max_weight_diff(one, two);
    std::printf("stage1 %s: max weight difference %.3g\n", phase, d);
    EXPECT_LE(d, 1e-5) << phase;
  }
  const double d2 = max_weight_diff(*latest_checkpoint(s2_one), *latest_checkpoint(s2_two));
  std::printf("stage2: max weight difference %.3g\n", d2);
  EXPECT_LE(d2, 1e-5);
  // The logged losses of the two runs agree as well.
  auto losses = [](const std::string& dir) {
    std::vector<double> v;
    std::ifstream in(dir + "/metrics.jsonl");
    for (std::string line; std::getline(in, line);) v.push_back(nlohmann::json::parse(line)["loss"].get<double>());
    return v;
  };
  for (const std::string& run : {s1_one + "/memoryless|" + s1_two + "/memoryless", s1_one + "/memory|" + s1_two + "/memory",
                                 s2_one + "|" + s2_two}) {
    const auto bar = run.find('|');
    const auto a = losses(run.substr(0, bar)), b = losses(run.substr(bar + 1));
    ASSERT_EQ(a.size(), b.size()) << run;
    for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 1e-5 * std::max(1.0, std::abs(a[i]))) << run << " step " << i + 1;
  }
}

TEST_F(TrainStages, Stage2ProbeLogsTheSampledActionError) {
  const std::string s1 = dir_->file("s1_probe");
  run_stage1(cfg(), files_, ae_, s1, {});
  const std::string out = dir_->file("s2_probe");
  run_stage2(cfg(), files_, resolve_stage1_checkpoint(s1, cfg()), out, {});  // tiny: probe_every = 2, log_every = 1
  std::ifstream in(out + "/metrics.jsonl");
  std::string line;
  std::vector<nlohmann::json> lines;
  while (std::getline(in, line)) lines.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(lines.size(), 4u);
  EXPECT_FALSE(lines[0].contains("probe_action_err"));
  ASSERT_TRUE(lines[1].contains("probe_action_err"));
  ASSERT_TRUE(lines[3].contains("probe_action_err"));
  EXPECT_GT(lines[1]["probe_action_err"].get<double>(), 0.0);
  // The baseline is a property of the fixed windows: the same at every probe.
  EXPECT_EQ(lines[1]["probe_mean_action_err"].get<double>(), lines[3]["probe_mean_action_err"].get<double>());
  core::Config bad = cfg();
  bad.set("stage2.log_every=3");
  EXPECT_THROW(Stage2Options::from(bad), mvam::Error);
}

// The keys both stages read outside their sections are refused by both, by name.
TEST(TrainStageOptions, SharedMemoryLossKeysAreValidatedByBothStages) {
  for (const char* kv : {"cue_gate.lambda=-1", "history.sigma_clip=-0.5", "policy.frame_stride=0",
                         "stage2.cache_min_draws=-1", "stage2.keep_every=-1"}) {
    core::Config c = core::Config::load_preset("tiny");
    c.set(kv);
    const std::string key = std::string(kv).substr(0, std::string(kv).find('='));
    for (const bool stage2 : {false, true}) {
      if (!stage2 && key.rfind("stage2.", 0) == 0) continue;
      try {
        stage2 ? (void)Stage2Options::from(c) : (void)Stage1Options::from(c);
        ADD_FAILURE() << kv << " accepted by stage " << (stage2 ? 2 : 1);
      } catch (const mvam::Error& e) {
        EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
      }
    }
  }
}

// The feature cache changes nothing but the cost: Stage 2 with cached backbone features logs the same losses and
// probes, and ends on the same weights, as recomputing them every step (none and pathway2, both backbones), to
// float32 rounding.
TEST_F(TrainStages, Stage2WithCachedFeaturesTrainsLikeRecomputingThem) {
  auto read_metrics = [](const std::string& dir) {
    std::ifstream in(dir + "/metrics.jsonl");
    std::vector<nlohmann::json> lines;
    for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
    return lines;
  };
  for (const std::string bb : {"unet", "dit"}) {
    core::Config c1 = cfg();
    c1.set("run.backbone=\"" + bb + "\"");
    const std::string s1 = dir_->file("s1_cache_" + bb);
    run_stage1(c1, files_, ae_, s1, {});
    for (const std::string variant : {"none", "pathway2"}) {
      SCOPED_TRACE(bb + "/" + variant);
      core::Config c = c1;
      c.set("run.variant=\"" + variant + "\"");
      const std::string ckpt = resolve_stage1_checkpoint(s1, c);
      std::vector<std::vector<nlohmann::json>> runs;
      std::vector<std::map<std::string, at::Tensor>> weights;
      for (const bool cached : {true, false}) {
        core::Config cc = c;
        cc.set(std::string("stage2.cache_features=") + (cached ? "true" : "false"));
        cc.set("stage2.cache_min_draws=0");  // 4 steps draw fewer windows than there are: cache anyway
        const std::string out = dir_->file("s2_cache_" + bb + variant + (cached ? "_on" : "_off"));
        weights.push_back(core::read_safetensors(run_stage2(cc, files_, ckpt, out, {}).last_checkpoint).tensors);
        runs.push_back(read_metrics(out));
      }
      ASSERT_EQ(runs[0].size(), 4u);
      ASSERT_EQ(runs[1].size(), runs[0].size());
      // Equal to float32 rounding: a batch's features differ from the cached ones by the BLAS summation order only.
      for (size_t i = 0; i < runs[0].size(); ++i)
        for (const char* key : {"loss", "action", "eos", "probe_action_err"})
          if (runs[0][i].contains(key)) {
            const double a = runs[0][i][key].get<double>(), b = runs[1][i][key].get<double>();
            EXPECT_NEAR(a, b, 1e-5 * std::max(1.0, std::abs(b))) << key << " at line " << i;
          }
      for (const auto& [k, v] : weights[0])
        if (k.rfind("model/", 0) == 0) EXPECT_TRUE(mvam::test::all_close(v, weights[1].at(k), 1e-4)) << k;
    }
  }
}

// Stage 2 of every variant that uses memory, for both backbones: what trains, what stays frozen, and that the
// checkpoint is a policy that acts. Pathway 1 only: the backbone's memory projections train, the action decoder
// has no memory input. Pathway 2 only: the backbone has no memory projections at all.
TEST_F(TrainStages, Stage2TrainsEachMemoryVariantOfBothBackbones) {
  for (const std::string bb : {"unet", "dit"}) {
    core::Config c1 = cfg();
    c1.set("run.backbone=\"" + bb + "\"");
    const std::string s1 = dir_->file("s1_variants_" + bb);
    run_stage1(c1, files_, ae_, s1, {});
    for (const std::string variant : {"pathway1", "pathway2", "full"}) {
      SCOPED_TRACE(bb + "/" + variant);
      core::Config c = c1;
      c.set("run.variant=\"" + variant + "\"");
      const std::string ckpt = resolve_stage1_checkpoint(s1, c);
      TrainSummary s = run_stage2(c, files_, ckpt, dir_->file("s2_" + bb + "_" + variant), {});
      EXPECT_EQ(s.end_step, 4);
      auto before = core::read_safetensors(ckpt).tensors;
      auto after = core::read_safetensors(s.last_checkpoint).tensors;
      const bool pathway1 = variant != "pathway2";
      int frozen = 0, moved_mem = 0, mem_tensors = 0;
      for (const auto& [k, v] : after) {
        if (k.rfind("model/backbone.", 0) != 0) continue;
        const bool mem = k.find("_mem") != std::string::npos || k.find("mem_proj") != std::string::npos;
        mem_tensors += mem;
        if (mem) {
          moved_mem += before.count(k) && !torch::equal(v, before.at(k));
        } else {
          ASSERT_TRUE(before.count(k)) << k;
          EXPECT_TRUE(torch::equal(v, before.at(k))) << k << " changed in Stage 2";
          ++frozen;
        }
      }
      EXPECT_GT(frozen, 10);
      EXPECT_EQ(mem_tensors > 0, pathway1);
      EXPECT_EQ(moved_mem > 0, pathway1);
      // pathway2 starts from the memoryless backbone (paper §4.5), so its Recap starts fresh in Stage 2.
      if (variant == "pathway2") EXPECT_EQ(before.count("model/recap.latents"), 0u);
      else EXPECT_FALSE(torch::equal(before.at("model/recap.latents"), after.at("model/recap.latents")));
      EXPECT_EQ(after.count("model/recap.latents"), 1u);
      // The action decoder reads G exactly when Pathway 2 is on.
      policy::Policy p = policy::Policy::load(s.last_checkpoint);
      const bool pathway2 = variant != "pathway1";
      if (bb == "unet") EXPECT_EQ(p.model()->action_head->options.use_memory(), pathway2);
      else EXPECT_EQ(p.model()->action_transformer->options.use_memory(), pathway2);
      p.reset();
      policy::PolicyObservation obs;
      obs.agentview_rgb = data::read_dataset(files_[0])[0].agentview_rgb[0];
      obs.proprio = at::zeros({p.processor().options().proprio_dim()});
      auto a = p.infer(obs, "move the block down");
      EXPECT_EQ(a.actions.sizes(), (at::IntArrayRef{p.horizon(), 7}));
      EXPECT_TRUE(torch::isfinite(a.actions).all().item<bool>());
      EXPECT_GE(a.completion, 0.0);
      EXPECT_LE(a.completion, 1.0);
    }
  }
}

}  // namespace
}  // namespace mvam::train
