// Closed-loop rollouts on real membench tasks and the end-to-end pipeline on the tiny preset.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <thread>

#include <torch/torch.h>

#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"
#include "memoryvam/core/safetensors.h"
#include "memoryvam/eval/pipeline.h"
#include "memoryvam/eval/report.h"
#include "memoryvam/eval/rollout.h"
#include "memoryvam/eval/rollout_result.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"
#include "memoryvam/train/stage1.h"
#include "memoryvam/train/trainer.h"
#include "support/fixture.h"

namespace {

namespace fs = std::filesystem;
using mvam::core::Config;

// A freshly initialised tiny policy whose Cue Gate is biased shut (q ≈ 0) or open (q ≈ 1).
mvam::policy::Policy tiny_policy(const std::string& task, double gate_bias) {
  torch::manual_seed(0);
  auto policy = mvam::policy::Policy::from_config(Config::load_preset("tiny"), {mvam::sim::find_task(task).instruction});
  torch::NoGradGuard g;
  policy.model()->cue_gate->fc2->bias.fill_(gate_bias);
  return policy;
}

TEST(Rollout, PolicyDrivesATaskInLockstep) {
  auto policy = tiny_policy("bowl_plate", -50.0);
  mvam::eval::RolloutOptions o;
  o.episodes = 3;
  o.num_envs = 2;  // two lockstep batches: 2 + 1
  o.max_steps = 12;
  std::vector<at::Tensor> frames;
  const auto r = mvam::eval::run_rollouts(policy, "bowl_plate", o, &frames);
  ASSERT_EQ(r.size(), 3u);
  ASSERT_EQ(frames.size(), 3u);
  for (size_t i = 0; i < r.size(); ++i) {
    EXPECT_EQ(r[i].seed, o.seed_base + static_cast<int64_t>(i));
    EXPECT_EQ(r[i].task, "bowl_plate");
    // The gate never fires, so every episode runs to the step limit.
    EXPECT_EQ(r[i].steps, 12);
    EXPECT_EQ(r[i].end_reason, mvam::metrics::EndReason::kTMax);
    EXPECT_GE(r[i].gate_trace.size(), 12u);
    EXPECT_EQ(frames[i].size(0), r[i].steps + 1);  // the reset frame plus one per executed action
    EXPECT_EQ(frames[i].size(3), 3);
    EXPECT_NO_THROW(r[i].validate());
  }
}

TEST(Rollout, GateStopsTheEpisode) {
  // A gate biased to q ≈ 1 must end every episode at its first decision, before any action.
  auto policy = tiny_policy("bowl_plate", 50.0);
  mvam::eval::RolloutOptions o;
  o.episodes = 2;
  o.max_steps = 30;
  const auto r = mvam::eval::run_rollouts(policy, "bowl_plate", o);
  for (const auto& e : r) {
    EXPECT_EQ(e.end_reason, mvam::metrics::EndReason::kGate);
    EXPECT_EQ(e.steps, 0);
    EXPECT_FALSE(e.success);
  }
}

TEST(Rollout, OracleStopLeavesTheStoppingToTheEnvironment) {
  // The same open gate does not stop an episode under the oracle; its q is still recorded.
  auto policy = tiny_policy("bowl_plate", 50.0);
  mvam::eval::RolloutOptions o;
  o.episodes = 2;
  o.max_steps = 10;
  o.oracle_stop = true;
  for (const auto& e : mvam::eval::run_rollouts(policy, "bowl_plate", o)) {
    EXPECT_NE(e.end_reason, mvam::metrics::EndReason::kGate);
    EXPECT_EQ(e.steps, 10);  // a random policy does not finish the task: t_max
    ASSERT_FALSE(e.gate_trace.empty());
    EXPECT_GT(e.gate_trace.front(), 0.99);
  }
}

TEST(Pipeline, PlanRejectsUnknownNames) {
  Config c = Config::load_preset("tiny");
  c.set("demo.tasks=[\"bowl_x9\"]");
  EXPECT_THROW(mvam::eval::PipelinePlan::from(c, "demo"), mvam::Error);
  Config v = Config::load_preset("tiny");
  v.set("demo.variants=[\"everything\"]");
  EXPECT_THROW(mvam::eval::PipelinePlan::from(v, "demo"), mvam::Error);
  EXPECT_THROW(mvam::eval::PipelinePlan::from(Config::load_preset("tiny"), "party"), mvam::Error);
  const auto p = mvam::eval::PipelinePlan::from(Config::load_preset("tiny"), "demo");
  EXPECT_EQ(p.tasks, std::vector<std::string>{"bowl_plate"});
  EXPECT_EQ(p.variants, (std::vector<std::string>{"none", "full"}));
}

TEST(PipelineSlow, DemoRunsEndToEndAndResumes) {
  mvam::test::TempDir dir;
  const Config cfg = Config::load_preset("tiny");
  auto plan = mvam::eval::PipelinePlan::from(cfg, "demo");
  plan.out_dir = dir.path();
  // A run stopped as by SIGINT once Stage 1 has started: the phase under way is marked interrupted, the ones
  // before it done; the next run resumes it and finishes.
  {
    std::atomic<bool> quit{false};
    std::thread watcher([&] {
      for (; !quit; std::this_thread::sleep_for(std::chrono::milliseconds(20)))
        if (fs::exists(dir.path() + "/stage1_unet")) {
          mvam::core::request_stop_for_test(SIGINT);
          return;
        }
    });
    EXPECT_THROW(mvam::eval::run_pipeline(cfg, plan), mvam::core::Interrupted);
    quit = true;
    watcher.join();
    mvam::core::request_stop_for_test(0);
    const auto stopped = mvam::eval::read_phases(dir.path() + "/report");
    ASSERT_FALSE(stopped.empty());
    EXPECT_EQ(stopped.front().status, "done") << stopped.front().name;
    EXPECT_EQ(stopped.back().status, "interrupted") << stopped.back().name;
  }
  const auto r = mvam::eval::run_pipeline(cfg, plan);
  EXPECT_TRUE(fs::exists(r.report_path));
  EXPECT_NE(r.summary_markdown.find("bowl_plate"), std::string::npos);
  for (const char* v : {"none", "full"}) {
    const auto eps = mvam::eval::read_episodes(dir.path() + "/eval/unet_" + std::string(v) + "/bowl_plate.json");
    EXPECT_EQ(eps.size(), 2u) << v;
  }
  // Held-out video prediction of the two Stage 1 phases is in the report, and Table 3c on their generated video.
  EXPECT_TRUE(fs::exists(dir.path() + "/heldout/bowl_plate.hdf5"));
  const auto video = mvam::eval::read_table_json(dir.path() + "/report/tables/09_video_prediction_unet.json");
  EXPECT_EQ(video.rows.size(), 4u);  // (memoryless, memory) x (bowl_plate, all)
  const auto stop = mvam::eval::read_table_json(dir.path() + "/report/tables/12_stop_ratio_generated_unet.json");
  EXPECT_EQ(stop.rows.size(), 2u);  // memoryless, memory
  std::ifstream report(r.report_path);
  const std::string text((std::istreambuf_iterator<char>(report)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("Held-out video prediction"), std::string::npos);
  const auto phases = mvam::eval::read_phases(dir.path() + "/report");
  ASSERT_FALSE(phases.empty());
  for (const auto& p : phases) EXPECT_EQ(p.status, "done") << p.name;

  // A second run finds every phase done and only rewrites the report.
  const auto again = mvam::eval::run_pipeline(cfg, plan);
  const auto phases2 = mvam::eval::read_phases(dir.path() + "/report");
  ASSERT_EQ(phases2.size(), phases.size());
  for (size_t i = 0; i < phases.size(); ++i) EXPECT_EQ(phases2[i].wall_s, phases[i].wall_s) << phases[i].name;
  EXPECT_LT(again.wall_seconds, r.wall_seconds);
}

TEST(Pipeline, ReproduceRunsEveryVariantAndSharesTheMemorylessPhase) {
  mvam::test::TempDir dir;
  const Config cfg = Config::load_preset("tiny");
  auto plan = mvam::eval::PipelinePlan::from(cfg, "reproduce");
  plan.out_dir = dir.path();
  plan.backbones = {"unet"};
  const auto r = mvam::eval::run_pipeline(cfg, plan);
  EXPECT_TRUE(fs::exists(r.report_path));
  for (const auto& p : mvam::eval::read_phases(dir.path() + "/report")) EXPECT_EQ(p.status, "done") << p.name;
  for (const char* v : {"none", "pathway1", "pathway2", "full"})
    EXPECT_EQ(mvam::eval::read_episodes(dir.path() + "/eval/unet_" + std::string(v) + "/bowl_plate.json").size(), 2u)
        << v;
  // The reconstruction ablation trains only its memory phase, warm-started from the main run's memoryless one.
  const auto main_ckpt = mvam::train::latest_checkpoint(dir.path() + "/stage1_unet/memoryless");
  const auto ablation_ckpt = mvam::train::latest_checkpoint(dir.path() + "/stage1_unet_norecon/memoryless");
  ASSERT_TRUE(main_ckpt && ablation_ckpt);
  EXPECT_EQ(fs::path(*main_ckpt).filename(), fs::path(*ablation_ckpt).filename());
  EXPECT_EQ(fs::file_size(*main_ckpt), fs::file_size(*ablation_ckpt));
  EXPECT_FALSE(fs::exists(dir.path() + "/stage1_unet_norecon/memoryless/metrics.jsonl"));
  EXPECT_TRUE(mvam::train::latest_checkpoint(dir.path() + "/stage1_unet_norecon/memory").has_value());
  // The gate of the full model and its ablation, replayed on the held-out demos as recorded and 2x slower.
  const auto replay = mvam::eval::read_table_json(dir.path() + "/report/tables/10_gate_replay_unet.json");
  ASSERT_EQ(replay.rows.size(), 4u);
  EXPECT_EQ(replay.rows[1][0].display, "full, 2x slower");
  EXPECT_DOUBLE_EQ(*replay.rows[0][1].value, 2.0);  // both held-out demos completed: t* known
  EXPECT_DOUBLE_EQ(*replay.rows[1][2].value, 2.0 * *replay.rows[0][2].value);  // t* doubles
}

// The tiny reproduce plan in `dir` for these backbones and variants, without the ablation, the shuffled control and
// held-out demos.
mvam::eval::PipelinePlan lean_plan(const Config& cfg, const std::string& dir, std::vector<std::string> backbones,
                                   std::vector<std::string> variants) {
  auto plan = mvam::eval::PipelinePlan::from(cfg, "reproduce");
  plan.out_dir = dir;
  plan.backbones = std::move(backbones);
  plan.variants = std::move(variants);
  plan.recon_ablation = plan.shuffled_control = false;
  plan.heldout_demos = 0;
  return plan;
}

TEST(Pipeline, ReproduceCountsTheShellGamesChoices) {
  mvam::test::TempDir dir;
  const Config cfg = Config::load_preset("tiny");
  auto plan = lean_plan(cfg, dir.path(), {"dit"}, {"none"});
  plan.tasks = {"shell_game", "bowl_plate"};
  mvam::eval::run_pipeline(cfg, plan);
  // One row, the shell game's (bowl_plate's episodes end in no choice), counting what the episode file records.
  const auto episodes = mvam::eval::read_episodes(dir.path() + "/eval/dit_none/shell_game.json");
  ASSERT_FALSE(episodes.empty());
  int chose = 0, right = 0;
  for (const auto& e : episodes) {
    const int64_t choice = e.task_facts.at("choice");
    chose += choice >= 0;
    right += choice >= 0 && choice == e.task_facts.at("answer");
  }
  const auto t = mvam::eval::read_table_json(dir.path() + "/report/tables/13_choices.json");
  ASSERT_EQ(t.rows.size(), 1u);
  const auto at = [&](const std::string& column) {
    const auto c = std::find(t.columns.begin(), t.columns.end(), column);
    EXPECT_NE(c, t.columns.end()) << column;
    return t.rows[0].at(static_cast<size_t>(c - t.columns.begin()));
  };
  EXPECT_EQ(at("task").display, "shell_game");
  EXPECT_EQ(*at("episodes").value, static_cast<double>(episodes.size()));
  EXPECT_EQ(*at("chose").value, chose);
  EXPECT_EQ(*at("right").value, right);
}

TEST(Pipeline, EqualComputeGivesTheMemorylessVariantItsOwnLongerStage1) {
  mvam::test::TempDir dir;
  const Config cfg = Config::load_preset("tiny");
  auto plan = mvam::eval::PipelinePlan::from(cfg, "reproduce");
  plan.out_dir = dir.path();
  plan.backbones = {"unet"};
  plan.variants = {"none", "full"};
  plan.recon_ablation = plan.shuffled_control = false;
  plan.equal_compute = true;
  mvam::eval::run_pipeline(cfg, plan);
  Config with_overrides = cfg;
  for (const auto& o : plan.overrides) with_overrides.set(o);
  const auto s1 = mvam::train::Stage1Options::from(with_overrides);
  // The none variant's memoryless run continued the shared phase to memoryless + memory steps ...
  const auto own = mvam::train::latest_checkpoint(dir.path() + "/stage1_unet_none/memoryless");
  ASSERT_TRUE(own.has_value());
  EXPECT_EQ(mvam::core::read_checkpoint_info(*own).step, s1.memoryless_steps + s1.max_steps);
  // ... and its Stage 2 started from it: the frozen backbone is that run's, not the shared phase's.
  const auto s2 = mvam::core::read_safetensors(*mvam::train::latest_checkpoint(dir.path() + "/stage2_unet_none"));
  const auto longer = mvam::core::read_safetensors(*own);
  const auto shared = mvam::core::read_safetensors(
      *mvam::train::latest_checkpoint(dir.path() + "/stage1_unet/memoryless"));
  const std::string key = "model/backbone.conv_in.weight";
  ASSERT_TRUE(s2.tensors.count(key) && longer.tensors.count(key));
  EXPECT_TRUE(torch::equal(s2.tensors.at(key), longer.tensors.at(key)));
  EXPECT_FALSE(torch::equal(s2.tensors.at(key), shared.tensors.at(key)));
}

TEST(Pipeline, EvaluatesEachBackboneBeforeTrainingTheNext) {
  mvam::test::TempDir dir;
  const Config cfg = Config::load_preset("tiny");
  mvam::eval::run_pipeline(cfg, lean_plan(cfg, dir.path(), {"unet", "dit"}, {"none"}));
  // phases.json lists phases in the order they first ran.
  std::vector<std::string> names;
  for (const auto& p : mvam::eval::read_phases(dir.path() + "/report")) names.push_back(p.name);
  const auto at = [&](const std::string& n) { return std::find(names.begin(), names.end(), n) - names.begin(); };
  ASSERT_LT(at("eval/dit/none"), static_cast<long>(names.size()));
  EXPECT_LT(at("stage2/unet/none"), at("eval/unet/none"));
  EXPECT_LT(at("eval/unet/none"), at("stage1/dit"));
  EXPECT_LT(at("stage2/dit/none"), at("eval/dit/none"));
}

}  // namespace
