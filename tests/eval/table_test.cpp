#include "memoryvam/eval/table.h"

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace mvam::eval {
namespace {

Table sample_table() {
  Table t;
  t.title = "demo";
  t.columns = {"variant", "a|b", "Avg."};
  t.rows.push_back({Cell::text("full"), Cell::number(42.5, 1), Cell::number(1.0 / 3.0, 3)});
  t.rows.push_back({Cell::text("no, memory"), Cell::missing(), Cell::integer(7)});
  t.notes.push_back("a note");
  return t;
}

TEST(Table, MarkdownCsvJson) {
  const auto t = sample_table();
  const std::string md = to_markdown(t);
  EXPECT_NE(md.find("### demo"), std::string::npos);
  EXPECT_NE(md.find("| variant | a\\|b | Avg. |"), std::string::npos) << md;
  EXPECT_NE(md.find("| full | 42.5 | 0.333 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| no, memory | — | 7 |"), std::string::npos) << md;
  EXPECT_EQ(to_csv(t), "variant,a|b,Avg.\nfull,42.5,0.3333333333\n\"no, memory\",,7\n");
  const Table back = table_from_json(to_json(t), "mem");
  ASSERT_EQ(back.rows.size(), 2u);
  EXPECT_EQ(back.columns, t.columns);
  EXPECT_DOUBLE_EQ(*back.rows[0][2].value, 1.0 / 3.0);
  EXPECT_TRUE(back.rows[1][1].is_missing);
  EXPECT_EQ(back.notes, t.notes);
}

TEST(Table, WriteReadAndValidate) {
  test::TempDir dir;
  write_table(sample_table(), dir.path(), "t");
  EXPECT_EQ(read_table_json(dir.file("t.json")).title, "demo");
  EXPECT_EQ(core::read_file(dir.file("t.csv")), to_csv(sample_table()));
  auto bad = sample_table();
  bad.rows[0].pop_back();
  EXPECT_THROW(to_markdown(bad), Error);
  EXPECT_THROW(table_from_json("{}", "x"), Error);
  EXPECT_EQ(parse_csv_line("a,\"b,\"\"c\"\"\",,d"), (std::vector<std::string>{"a", "b,\"c\"", "", "d"}));
}

}  // namespace
}  // namespace mvam::eval
