#include "memoryvam/eval/report.h"

#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/eval/plot.h"
#include "memoryvam/eval/table.h"
#include "support/fixture.h"

namespace mvam::eval {
namespace {

TEST(Report, PhasesUpsertAndDuration) {
  test::TempDir dir;
  EXPECT_TRUE(read_phases(dir.path()).empty());
  record_phase(dir.path(), {"collect", 10.0, "done", ""});
  record_phase(dir.path(), {"stage1", 100.0, "running", ""});
  record_phase(dir.path(), {"stage1", 3725.0, "done", "resumed once"});
  const auto p = read_phases(dir.path());
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[1].status, "done");
  EXPECT_DOUBLE_EQ(p[1].wall_s, 3725.0);
  EXPECT_EQ(p[1].note, "resumed once");
  EXPECT_EQ(format_duration(12.34), "12.3 s");
  EXPECT_EQ(format_duration(185), "3 min 05 s");
  EXPECT_EQ(format_duration(3725), "1 h 02 min");
}

TEST(Report, AssemblesTablesPlotsConfigsAndTimes) {
  test::TempDir dir;
  const std::string d = dir.path();
  core::write_file_atomic(d + "/report_meta.json",
                          R"({"title": "demo run", "command": "memoryvam demo", "notes": ["tiny"]})");
  record_phase(d, {"collect", 30.0, "done", ""});
  record_phase(d, {"eval", 90.0, "done", ""});
  core::make_dirs(d + "/tables");
  core::make_dirs(d + "/plots");
  core::make_dirs(d + "/configs");
  Table t;
  t.title = "Table 2";
  t.columns = {"variant", "shell game"};
  t.rows.push_back({Cell::text("full"), Cell::number(55.0, 1)});
  write_table(t, d + "/tables", "02_table2");
  Table t1 = t;
  t1.title = "Table 1";
  write_table(t1, d + "/tables", "01_table1");
  write_bar_chart(BarChart{"s", "%", {"full"}, {55.0}}, d + "/plots/success.png");
  core::write_file_atomic(d + "/configs/small.toml", "[run]\nseed = 0\n");

  const std::string path = write_report(d);
  EXPECT_EQ(path, d + "/report.md");
  const std::string md = core::read_file(path);
  EXPECT_EQ(md.rfind("# demo run\n", 0), 0u) << md;
  EXPECT_NE(md.find("Command: `memoryvam demo`"), std::string::npos);
  EXPECT_NE(md.find("| collect | done | 30.0 s | 30.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| **total** |  | 2 min 00 s | 120.0 |"), std::string::npos) << md;
  EXPECT_LT(md.find("### Table 1"), md.find("### Table 2"));  // sorted by file name
  EXPECT_NE(md.find("| full | 55.0 |"), std::string::npos);
  EXPECT_NE(md.find("[02_table2.csv](tables/02_table2.csv)"), std::string::npos);
  EXPECT_NE(md.find("![success](plots/success.png)"), std::string::npos);
  EXPECT_NE(md.find("```toml\n[run]\nseed = 0\n```"), std::string::npos) << md;
}

TEST(Report, ProcessesRecordingPhasesSideBySideLoseNoUpdate) {
  test::TempDir dir;
  constexpr int kPerProcess = 40;
  std::vector<pid_t> pids;
  for (const char* lane : {"unet", "dit"}) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      for (int i = 0; i < kPerProcess; ++i)
        record_phase(dir.path(), {std::string(lane) + "/" + std::to_string(i), 1.0, "done", "", lane});
      ::_exit(0);
    }
    pids.push_back(pid);
  }
  for (pid_t p : pids) {
    int status = 0;
    ::waitpid(p, &status, 0);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
  const auto phases = read_phases(dir.path());
  EXPECT_EQ(phases.size(), 2u * kPerProcess);
  for (const auto& p : phases) EXPECT_EQ(p.name.substr(0, p.lane.size()), p.lane) << p.name;
}

TEST(Report, LanesGetAColumnAndTheWallTimeOfTheLongestLane) {
  test::TempDir dir;
  const std::string d = dir.path();
  record_phase(d, {"collect", 30.0, "done", ""});
  record_phase(d, {"stage1/unet", 100.0, "done", "", "unet"});
  record_phase(d, {"eval/unet", 20.0, "done", "", "unet"});
  record_phase(d, {"stage1/dit", 90.0, "done", "", "dit"});
  const std::string md = render_report(d);
  EXPECT_NE(md.find("| phase | lane | status |"), std::string::npos) << md;
  EXPECT_NE(md.find("| stage1/unet | unet | done | 1 min 40 s | 100.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| **total** |  |  | 4 min 00 s | 240.0 |"), std::string::npos) << md;
  // 30 s alone, then the lanes side by side: unet's 120 s is the longer.
  EXPECT_NE(md.find("| **wall time at least, lanes side by side** |  |  | 2 min 30 s | 150.0 |"), std::string::npos) << md;
}

TEST(Report, LanesClaimEachPhaseOnceAfterWhatItReads) {
  test::TempDir dir;
  const std::string d = dir.path();
  // A, then B after A; C on its own; D after B.
  const std::vector<PhaseCandidate> c = {{"A", {}}, {"B", {"A"}}, {"C", {}}, {"D", {"B"}}};
  EXPECT_EQ(claim_phase(d, c, "lane1").name, "A");
  const PhaseClaim second = claim_phase(d, c, "lane2");  // B waits for A: C is next
  EXPECT_EQ(second.name, "C");
  const PhaseClaim third = claim_phase(d, c, "lane2");
  EXPECT_EQ(third.name, "");
  EXPECT_TRUE(third.waiting);
  const auto running = read_phases(d);
  ASSERT_EQ(running.size(), 2u);
  EXPECT_EQ(running[0].status, "running");
  EXPECT_EQ(running[0].lane, "lane1");
  EXPECT_EQ(running[0].pid, static_cast<int64_t>(::getpid()));
  record_phase(d, {"A", 1.0, "done", "", "lane1"});
  EXPECT_EQ(claim_phase(d, c, "lane1").name, "B");
  // B fails: D, which reads from it, is neither free nor waited for; C's lane then has nothing left.
  record_phase(d, {"B", 1.0, "failed", "", "lane1"});
  record_phase(d, {"C", 1.0, "done", "", "lane2"});
  const PhaseClaim last = claim_phase(d, c, "lane2");
  EXPECT_EQ(last.name, "");
  EXPECT_FALSE(last.waiting);
  // The next invocation retries what failed or was left running.
  record_phase(d, {"C", 0.0, "running", "", "lane2", static_cast<int64_t>(::getpid())});
  release_phases(d);
  for (const auto& p : read_phases(d)) EXPECT_NE(p.status == "running" || p.status == "failed", true) << p.name;
  EXPECT_EQ(claim_phase(d, c, "lane1").name, "B");
  // A phase left running by a process that is gone is free again.
  const pid_t gone = ::fork();
  ASSERT_GE(gone, 0);
  if (gone == 0) ::_exit(0);
  ::waitpid(gone, nullptr, 0);
  record_phase(d, {"B", 0.0, "running", "", "lane9", static_cast<int64_t>(gone)});
  EXPECT_EQ(claim_phase(d, c, "lane1").name, "B");
}

TEST(Report, ErrorsNameTheFile) {
  test::TempDir dir;
  EXPECT_THROW(render_report(dir.file("nope")), Error);
  core::write_file_atomic(dir.file("phases.json"), "{not json");
  try {
    render_report(dir.path());
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("phases.json"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mvam::eval
