#include "memoryvam/eval/rollout_result.h"

#include <fstream>

#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace mvam::eval {
namespace {

std::vector<metrics::EpisodeResult> sample_episodes() {
  metrics::EpisodeResult a;
  a.task = "bowl_x3";
  a.seed = 1000003;
  a.variant = "full";
  a.backbone = "unet";
  a.success = true;
  a.subgoals_done = 3;
  a.subgoals_total = 3;
  a.steps = 171;
  a.end_reason = metrics::EndReason::kGate;
  a.gate_trace = {0.0, 0.125, 0.5, 0.9375};
  a.completion_step = 2;
  metrics::EpisodeResult b = a;
  b.task = "shell, game \"quoted\"";  // exercises CSV quoting
  b.seed = 1000004;
  b.variant = "none";
  b.success = false;
  b.subgoals_done = 1;
  b.steps = 400;
  b.end_reason = metrics::EndReason::kTMax;
  b.gate_trace.clear();
  b.completion_step = -1;
  metrics::EpisodeResult c = b;
  c.task = "shell_game";
  c.end_reason = metrics::EndReason::kEnvDone;
  c.env_reason = "knocked_over";  // the environment's own word, kept beside the folded reason
  c.task_facts = {{"answer", 2}, {"choice", 0}, {"aim", 0}, {"swaps", 3}, {"start", 1}};
  return {a, b, c};
}

// The CSV keeps the fixed columns only: it reads back without the task facts.
void expect_same(const std::vector<metrics::EpisodeResult>& x, const std::vector<metrics::EpisodeResult>& y,
                 bool with_facts = true) {
  ASSERT_EQ(x.size(), y.size());
  for (size_t i = 0; i < x.size(); ++i) {
    EXPECT_EQ(x[i].task, y[i].task);
    EXPECT_EQ(x[i].seed, y[i].seed);
    EXPECT_EQ(x[i].variant, y[i].variant);
    EXPECT_EQ(x[i].backbone, y[i].backbone);
    EXPECT_EQ(x[i].success, y[i].success);
    EXPECT_EQ(x[i].subgoals_done, y[i].subgoals_done);
    EXPECT_EQ(x[i].subgoals_total, y[i].subgoals_total);
    EXPECT_EQ(x[i].steps, y[i].steps);
    EXPECT_EQ(x[i].end_reason, y[i].end_reason);
    EXPECT_EQ(x[i].env_reason, y[i].env_reason);
    EXPECT_EQ(x[i].completion_step, y[i].completion_step);
    EXPECT_EQ(x[i].gate_trace, y[i].gate_trace);
    if (with_facts)
      EXPECT_EQ(x[i].task_facts, y[i].task_facts);
    else
      EXPECT_TRUE(x[i].task_facts.empty());
  }
}

TEST(RolloutResult, TieredSuccessAndEndReasonNames) {
  auto e = sample_episodes()[1];
  EXPECT_DOUBLE_EQ(e.tiered_success(), 1.0 / 3.0);
  for (metrics::EndReason r : metrics::all_end_reasons()) EXPECT_EQ(metrics::parse_end_reason(to_string(r)), r);
  EXPECT_EQ(to_string(metrics::EndReason::kTMax), "t_max");
  EXPECT_THROW(metrics::parse_end_reason("timeout"), Error);
}

TEST(RolloutResult, JsonJsonlAndCsvRoundTrip) {
  test::TempDir dir;
  const auto eps = sample_episodes();
  write_episodes_json(dir.file("e.json"), eps);
  expect_same(read_episodes(dir.file("e.json")), eps);
  for (const auto& e : eps) append_episode_jsonl(dir.file("e.jsonl"), e);
  expect_same(read_episodes(dir.file("e.jsonl")), eps);
  write_episodes_csv(dir.file("e.csv"), eps);
  expect_same(read_episodes(dir.file("e.csv")), eps, /*with_facts=*/false);
  // A record written before env_reason existed reads with it empty.
  std::string old = episode_to_json(eps[2]);
  const std::string field = "\"env_reason\":\"knocked_over\",";
  ASSERT_NE(old.find(field), std::string::npos) << old;
  old.erase(old.find(field), field.size());
  {
    std::ofstream f(dir.file("old.jsonl"));
    f << old << "\n";
  }
  EXPECT_EQ(read_episodes(dir.file("old.jsonl")).at(0).env_reason, "");
  // So does a CSV file without its column.
  std::ofstream(dir.file("old.csv"))
      << "task,seed,variant,backbone,success,subgoals_done,subgoals_total,tiered_success,steps,end_reason,"
         "completion_step,gate_trace\nshell_game,7,full,dit,0,0,1,0,40,env_done,-1,0.5 0.25\n";
  const auto old_csv = read_episodes(dir.file("old.csv"));
  ASSERT_EQ(old_csv.size(), 1u);
  EXPECT_EQ(old_csv[0].env_reason, "");
  EXPECT_EQ(old_csv[0].completion_step, -1);
  EXPECT_EQ(old_csv[0].gate_trace, (std::vector<double>{0.5, 0.25}));
}

TEST(RolloutResult, RejectsBadRecords) {
  test::TempDir dir;
  auto e = sample_episodes()[0];
  e.subgoals_done = 4;  // more than the goal length
  EXPECT_THROW(e.validate(), Error);
  EXPECT_THROW(append_episode_jsonl(dir.file("x.jsonl"), e), Error);
  {
    std::ofstream f(dir.file("bad.jsonl"));
    f << episode_to_json(sample_episodes()[0]) << "\n{\"task\": \"bowl_x3\"}\n";
  }
  try {
    read_episodes(dir.file("bad.jsonl"));
    FAIL() << "expected an error";
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("line 2"), std::string::npos) << err.what();
  }
  EXPECT_THROW(read_episodes(dir.file("e.txt")), Error);
}

}  // namespace
}  // namespace mvam::eval
