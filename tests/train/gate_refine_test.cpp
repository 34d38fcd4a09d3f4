// Refining the Cue Gate on rollouts (train/gate_refine.h): the episode-level success of the gate's first firing,
// and a refinement that must learn a stop signal carried only by the memory.
#include "memoryvam/train/gate_refine.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"

namespace {

using mvam::train::GateRollouts;

constexpr int64_t kVis = 6, kMem = 4, kK = 2, kLang = 3;

mvam::policy::GateInputs inputs(const at::Tensor& vis, const at::Tensor& mem) {
  return {vis.view({1, kVis}), mem.view({1, kK, kMem}), torch::ones({1, kK}, torch::kBool), torch::ones({1, kLang})};
}

// Episode of `rows` replans that becomes complete at row `done_at` (-1: never); the stop cue is in the memory only.
void add_episode(GateRollouts& d, const std::string& task, int64_t rows, int64_t done_at, bool success_at_end,
                 at::Generator& gen) {
  d.episodes.push_back({task, static_cast<int64_t>(d.episodes.size()), success_at_end});
  for (int64_t i = 0; i < rows; ++i) {
    const bool complete = done_at >= 0 && i >= done_at;
    at::Tensor mem = 0.3 * torch::randn({kK, kMem}, gen);
    mem.select(1, 0).add_(complete ? 2.0 : -2.0);
    d.add(inputs(torch::randn({kVis}, gen), mem), 0, complete, complete ? 1 : 0,
          static_cast<int64_t>(d.episodes.size()) - 1);
  }
}

mvam::memory::CueGate small_gate() {
  return mvam::memory::CueGate(
      mvam::memory::CueGateOptions().d_vis(kVis).d_mem(kMem).d_lang(kLang).d_gate(8));
}

TEST(GateSuccess, FirstFiringDecidesAndUnfiredEpisodesKeepTheirEnd) {
  GateRollouts d;
  auto gen = at::detail::createCPUGenerator(1);
  add_episode(d, "a", 4, 2, true, gen);    // rows 0..3, complete from row 2
  add_episode(d, "a", 4, -1, false, gen);  // never complete
  add_episode(d, "b", 3, 1, true, gen);
  // q per row: episode 0 fires at row 1 (too early), episode 1 never, episode 2 fires at row 2 (complete).
  const at::Tensor q = torch::tensor({0.1f, 0.7f, 0.9f, 0.9f, 0.2f, 0.2f, 0.2f, 0.2f, 0.1f, 0.3f, 0.8f});
  const auto s = mvam::train::gate_success(d, q, 0.5, {true, true, true});
  EXPECT_DOUBLE_EQ(s.at("a"), 0.0);  // early stop fails; the unfired one ends unsuccessful
  EXPECT_DOUBLE_EQ(s.at("b"), 1.0);
  // A higher τ lets episode 0 run to its end (success_at_end = true).
  EXPECT_DOUBLE_EQ(mvam::train::gate_success(d, q, 0.95, {true, true, true}).at("a"), 0.5);
  // Episodes left out do not count.
  EXPECT_EQ(mvam::train::gate_success(d, q, 0.5, {false, false, true}).count("a"), 0u);
  EXPECT_THROW(mvam::train::gate_success(d, q.narrow(0, 0, 5), 0.5, {true, true, true}), mvam::Error);
}

TEST(RefineCueGate, LearnsAStopCueCarriedOnlyByTheMemory) {
  torch::manual_seed(0);
  GateRollouts d;
  auto gen = at::detail::createCPUGenerator(7);
  for (int e = 0; e < 40; ++e) add_episode(d, e % 2 ? "x3" : "x1", 12, e % 4 == 3 ? -1 : 4 + e % 5, e % 4 != 3, gen);
  auto gate = small_gate();
  mvam::train::GateRefineOptions o;
  o.steps = 300;
  o.batch_size = 64;
  o.lr = 3e-3;
  o.eval_every = 50;
  const auto r = mvam::train::refine_cue_gate(gate, d, 0.5, o);
  EXPECT_LT(r.val_loss_after, 0.5 * r.val_loss_before);
  EXPECT_GT(r.best_step, 0);
  ASSERT_EQ(r.tasks.size(), 2u);
  for (const auto& t : r.tasks) {
    EXPECT_EQ(t.val_episodes, 4);  // every 5th of 20 episodes per task
    // Held out: x1 episodes 4, 9, 14, 19 (e = 8, 18, 28, 38) all complete; x3 (e = 9, 19, 29, 39) half never do.
    EXPECT_DOUBLE_EQ(t.success_after, t.task == "x1" ? 1.0 : 0.5) << t.task;
  }
  EXPECT_GT(r.tau, 0.0);
  EXPECT_LT(r.tau, 1.0);
  EXPECT_EQ(r.log.size(), 6u);
  EXPECT_EQ(r.train_rows + r.val_rows, d.size());
}

TEST(RefineCueGate, RefusesDataWithoutBothClassesOrHeldOutEpisodes) {
  auto gen = at::detail::createCPUGenerator(3);
  GateRollouts never;
  for (int e = 0; e < 10; ++e) add_episode(never, "t", 5, -1, false, gen);
  auto gate = small_gate();
  EXPECT_THROW(mvam::train::refine_cue_gate(gate, never, 0.5), mvam::Error);
  GateRollouts few;
  add_episode(few, "t", 5, 2, true, gen);
  EXPECT_THROW(mvam::train::refine_cue_gate(gate, few, 0.5), mvam::Error);
  mvam::train::GateRefineOptions bad;
  bad.steps = 0;
  EXPECT_THROW(bad.validate(), mvam::Error);
  bad = {};
  bad.val_fraction = 0.9;
  EXPECT_THROW(bad.validate(), mvam::Error);
  GateRollouts d;
  EXPECT_THROW(d.add(mvam::policy::GateInputs{}, 0, false, 0, 0), mvam::Error);  // no gate inputs (variant none)
}

TEST(GateRollouts, SaveAndLoadRoundTripAndForeignFilesAreRefused) {
  GateRollouts d;
  d.source = "/x/full.safetensors";
  auto gen = at::detail::createCPUGenerator(5);
  add_episode(d, "a", 3, 1, true, gen);
  add_episode(d, "b", 2, -1, false, gen);
  const auto dir = std::filesystem::temp_directory_path() / "mvam_gate_rollouts_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "rollouts.safetensors").string();
  mvam::train::save_gate_rollouts(path, d);
  const GateRollouts r = mvam::train::load_gate_rollouts(path);
  EXPECT_EQ(r.source, d.source);
  ASSERT_EQ(r.size(), d.size());
  ASSERT_EQ(r.episodes.size(), 2u);
  EXPECT_EQ(r.episodes[1].task, "b");
  EXPECT_FALSE(r.episodes[1].success_at_end);
  EXPECT_EQ(r.complete, d.complete);
  EXPECT_EQ(r.subgoals, d.subgoals);
  EXPECT_EQ(r.episode, d.episode);
  for (int64_t i = 0; i < d.size(); ++i) {
    EXPECT_TRUE(torch::equal(r.vis[i], d.vis[i]));
    EXPECT_TRUE(torch::equal(r.memory[i], d.memory[i]));
    EXPECT_TRUE(torch::equal(r.memory_mask[i], d.memory_mask[i]));
  }
  // A file written before the subgoal count was recorded loads with -1 per row.
  mvam::core::TensorFile old = mvam::core::read_safetensors(path);
  old.tensors.erase("subgoals");
  mvam::core::write_safetensors(path, old);
  EXPECT_EQ(mvam::train::load_gate_rollouts(path).subgoals, std::vector<int64_t>(d.size(), -1));
  // A safetensors file of another kind, and one whose rows name a missing episode.
  mvam::core::TensorFile other;
  other.tensors["x"] = torch::zeros({2});
  mvam::core::write_safetensors(path, other);
  EXPECT_THROW(mvam::train::load_gate_rollouts(path), mvam::Error);
  GateRollouts bad = d;
  bad.episode.back() = 7;
  mvam::train::save_gate_rollouts(path, bad);
  EXPECT_THROW(mvam::train::load_gate_rollouts(path), mvam::Error);
  std::filesystem::remove_all(dir);
}

}  // namespace
