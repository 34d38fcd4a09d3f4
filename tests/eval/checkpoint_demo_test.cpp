// The checkpoint demo on two freshly initialised tiny policies: every setting from the same seeds, the tables with
// their intervals, the gate plot and one video per setting; a missing checkpoint names the way out.
#include "memoryvam/eval/checkpoint_demo.h"

#include <filesystem>

#include <fmt/format.h>
#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/eval/rollout_result.h"
#include "memoryvam/eval/table.h"
#include "memoryvam/policy/policy.h"
#include "memoryvam/sim/task.h"
#include "support/fixture.h"
#include "support/temp_dir.h"

namespace mvam::eval {
namespace {

namespace fs = std::filesystem;

void save_tiny_policy(const std::string& variant, const std::string& path, const std::string& task = "bowl_plate") {
  torch::manual_seed(0);
  core::Config cfg = core::Config::load_preset("tiny");
  cfg.set("run.variant=\"" + variant + "\"");
  cfg.set("policy.max_steps=12");
  policy::Policy::from_config(cfg, {sim::find_task(task).instruction}).save(path);
}

TEST(CheckpointDemo, EvaluatesEverySettingOnTheSameSeeds) {
  mvam::test::TempDir dir;
  core::Config cfg = core::Config::load_preset("tiny");
  EXPECT_THROW(
      {
        cfg.set("demo.checkpoints=\"" + dir.file("nothing") + "\"");
        CheckpointDemoPlan::from(cfg);
      },
      Error);
  save_tiny_policy("full", dir.file("full.safetensors"));
  save_tiny_policy("none", dir.file("none.safetensors"));
  cfg.set("demo.checkpoints=\"" + dir.path() + "\"");
  cfg.set("demo.out_dir=\"" + dir.file("out") + "\"");
  CheckpointDemoPlan plan = CheckpointDemoPlan::from(cfg);
  EXPECT_EQ(plan.tasks, std::vector<std::string>{"bowl_plate"});
  plan.episodes = 2;
  const auto r = run_checkpoint_demo(plan);
  ASSERT_TRUE(fs::exists(r.report_path));
  const Table t = read_table_json(plan.out_dir + "/success.json");
  ASSERT_EQ(t.rows.size(), 3u);
  EXPECT_EQ(t.rows[2][0].display, "full_shuffled");
  EXPECT_EQ(t.columns.size(), 3u);  // setting, bowl_plate %, its interval
  EXPECT_NE(t.rows[0][2].display.find("["), std::string::npos);
  EXPECT_EQ(read_table_json(plan.out_dir + "/base_skill.json").rows.size(), 2u);
  // The same seeds for every setting; one video each, of the first seed.
  const auto none = read_episodes(plan.out_dir + "/episodes_none.json");
  const auto shuffled = read_episodes(plan.out_dir + "/episodes_full_shuffled.json");
  ASSERT_EQ(none.size(), 2u);
  EXPECT_EQ(none[1].seed, shuffled[1].seed);
  for (const char* v : {"none", "full", "full_shuffled"})
    EXPECT_TRUE(fs::exists(fmt::format("{}/videos/bowl_plate_unet_{}_seed{}.mp4", plan.out_dir, v, none[0].seed))) << v;
  EXPECT_TRUE(fs::exists(plan.out_dir + "/gate_bowl_plate.png"));
  EXPECT_NE(r.summary_markdown.find("Base skill"), std::string::npos);
}

// On the shell game the demo adds the choices table, one row per setting (here no episode gets past the shuffle).
TEST(CheckpointDemo, ReportsTheShellGameChoices) {
  mvam::test::TempDir dir;
  save_tiny_policy("full", dir.file("full.safetensors"), "shell_game");
  save_tiny_policy("none", dir.file("none.safetensors"), "shell_game");
  core::Config cfg = core::Config::load_preset("tiny");
  cfg.set("demo.checkpoints=\"" + dir.path() + "\"");
  cfg.set("demo.out_dir=\"" + dir.file("out") + "\"");
  CheckpointDemoPlan plan = CheckpointDemoPlan::from(cfg);
  plan.tasks = {"shell_game"};
  plan.base_task.clear();
  plan.episodes = 1;
  const auto r = run_checkpoint_demo(plan);
  const Table t = read_table_json(plan.out_dir + "/choices.json");
  ASSERT_EQ(t.rows.size(), 3u);
  EXPECT_EQ(t.rows[0][0].display, "none");
  EXPECT_EQ(t.rows[2][0].display, "full_shuffled");
  EXPECT_EQ(t.rows[0][4].value, 0.0);  // chose: a 12-step episode ends during the shuffle
  EXPECT_NE(r.summary_markdown.find("Choices"), std::string::npos);
}

}  // namespace
}  // namespace mvam::eval
