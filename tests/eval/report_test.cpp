#include "memoryvam/eval/report.h"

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
