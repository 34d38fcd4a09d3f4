#include "memoryvam/eval/choice_table.h"

#include "support/fixture.h"

namespace mvam::eval {
namespace {

metrics::EpisodeResult pick(const std::string& variant, int64_t answer, int64_t choice, int64_t aim) {
  metrics::EpisodeResult e;
  e.task = "shell_game";
  e.variant = variant;
  e.backbone = "dit";
  e.subgoals_total = 1;
  e.task_facts = {{"answer", answer}, {"choice", choice}, {"aim", aim}};
  return e;
}

Cell cell(const Table& t, size_t row, const std::string& column) {
  for (size_t c = 0; c < t.columns.size(); ++c)
    if (t.columns[c] == column) return t.rows.at(row).at(c);
  ADD_FAILURE() << "no column " << column;
  return Cell::missing();
}
double value(const Table& t, size_t row, const std::string& column) { return cell(t, row, column).value.value_or(-1); }
std::string text(const Table& t, size_t row, const std::string& column) { return cell(t, row, column).display; }

TEST(ChoiceTable, CountsRightChoicesAgainstTheChanceOfTheSameLeaning) {
  // "none" always picks slot 2 when it picks; answers among its choices are 0, 0, 2, 1: right 1 of 4, and chance
  // P(choice=2) * P(answer=2) = 1 * 1/4 = 25 %. It aims at 2 in all five episodes (answers 0, 0, 2, 1, 2): right 2,
  // chance 1 * 2/5 = 40 %.
  std::vector<metrics::EpisodeResult> eps = {pick("none", 0, 2, 2), pick("none", 0, 2, 2), pick("none", 2, 2, 2),
                                             pick("none", 1, 2, 2), pick("none", 2, -1, 2)};
  // "full" chooses 0, 1, 1 on answers 0, 1, 0: right 2 of 3; chance = P(c=0)P(a=0) + P(c=1)P(a=1)
  // = 1/3 * 2/3 + 2/3 * 1/3 = 4/9.
  for (const auto& [a, c] : std::vector<std::pair<int64_t, int64_t>>{{0, 0}, {1, 1}, {0, 1}})
    eps.push_back(pick("full", a, c, c));
  metrics::EpisodeResult other;  // a task without facts is not a row
  other.task = "bowl_x3";
  other.variant = "none";
  eps.push_back(other);

  const Table t = choice_table(eps);
  ASSERT_EQ(t.rows.size(), 2u);
  EXPECT_EQ(t.rows[0][0].display, "none");
  EXPECT_EQ(value(t, 0, "episodes"), 5);
  EXPECT_EQ(value(t, 0, "chose"), 4);
  EXPECT_EQ(value(t, 0, "right"), 1);
  EXPECT_NEAR(value(t, 0, "right %"), 25.0, 1e-9);
  EXPECT_NEAR(value(t, 0, "chance %"), 25.0, 1e-9);
  EXPECT_EQ(text(t, 0, "chose by option"), "0 / 0 / 4");
  EXPECT_EQ(text(t, 0, "answers of the choices"), "2 / 1 / 1");
  EXPECT_EQ(value(t, 0, "aimed right"), 2);
  EXPECT_NEAR(value(t, 0, "aimed right %"), 40.0, 1e-9);
  EXPECT_NEAR(value(t, 0, "aim chance %"), 40.0, 1e-9);
  EXPECT_EQ(t.rows[1][0].display, "full");
  EXPECT_NEAR(value(t, 1, "right %"), 200.0 / 3.0, 1e-9);
  EXPECT_NEAR(value(t, 1, "chance %"), 400.0 / 9.0, 1e-9);
}

TEST(ChoiceTable, NoChoicesGiveNoRowsAndMissingPercentages) {
  EXPECT_TRUE(choice_table({}).rows.empty());
  const Table t = choice_table({pick("full", 1, -1, 0)});
  ASSERT_EQ(t.rows.size(), 1u);
  EXPECT_EQ(value(t, 0, "chose"), 0);
  EXPECT_TRUE(t.rows[0][6].is_missing);  // right % of no choices
  EXPECT_TRUE(t.rows[0][7].is_missing);
  EXPECT_TRUE(t.rows[0][8].is_missing);  // nothing chosen, by option
  EXPECT_EQ(value(t, 0, "aim chance %"), 0.0);  // aimed at 0, the answer was 1
}

}  // namespace
}  // namespace mvam::eval
