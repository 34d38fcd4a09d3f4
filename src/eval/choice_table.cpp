#include "memoryvam/eval/choice_table.h"

#include <map>
#include <string>
#include <tuple>

namespace mvam::eval {

namespace {

// Right answers and the chance of them among pairs (pick, answer), pick >= 0.
struct PickCount {
  int64_t counted = 0, right = 0;
  std::map<int64_t, int64_t> picks, answers;

  void add(int64_t pick, int64_t answer) {
    ++counted;
    right += pick == answer;
    ++picks[pick];
    ++answers[answer];
  }
  // Both percentages need counted > 0 (pct_or_missing checks it).
  double right_pct() const { return 100.0 * right / counted; }
  double chance_pct() const {
    double p = 0;
    for (const auto& [option, n] : picks) {
      const auto it = answers.find(option);
      if (it != answers.end()) p += double(n) * double(it->second);
    }
    return 100.0 * p / (double(counted) * double(counted));
  }
};

struct Group {
  int64_t episodes = 0;
  PickCount choice, aim;
};

Cell pct_or_missing(const PickCount& c, double (PickCount::*pct)() const) {
  return c.counted > 0 ? Cell::number((c.*pct)(), 1) : Cell::missing();
}

// "11 / 12 / 21": the count of each option from 0 to the largest seen (for the shell game: left / middle / right).
Cell counts_by_option(const std::map<int64_t, int64_t>& counts) {
  if (counts.empty()) return Cell::missing();
  std::string text;
  for (int64_t option = 0; option <= counts.rbegin()->first; ++option) {
    const auto it = counts.find(option);
    text += (option > 0 ? " / " : "") + std::to_string(it == counts.end() ? 0 : it->second);
  }
  return Cell::text(text);
}

}  // namespace

Table choice_table(const std::vector<metrics::EpisodeResult>& episodes) {
  using Key = std::tuple<std::string, std::string, std::string>;
  std::vector<Key> order;
  std::map<Key, Group> groups;
  for (const auto& e : episodes) {
    const auto answer = e.task_facts.find("answer"), choice = e.task_facts.find("choice");
    if (answer == e.task_facts.end() || choice == e.task_facts.end()) continue;
    const Key key{e.variant, e.backbone, e.task};
    auto [it, fresh] = groups.try_emplace(key);
    if (fresh) order.push_back(key);
    Group& g = it->second;
    ++g.episodes;
    if (choice->second >= 0) g.choice.add(choice->second, answer->second);
    if (const auto aim = e.task_facts.find("aim"); aim != e.task_facts.end()) g.aim.add(aim->second, answer->second);
  }
  Table t;
  t.title = "Choices: how often the episode chose, and chose right, against chance";
  t.columns = {"variant",       "backbone",     "task",        "episodes",      "chose",
               "right",         "right %",      "chance %",    "chose by option", "answers of the choices",
               "aimed right",   "aimed right %", "aim chance %"};
  for (const auto& key : order) {
    const Group& g = groups.at(key);
    const auto& [variant, backbone, task] = key;
    const Cell aimed_right = g.aim.counted > 0 ? Cell::integer(g.aim.right) : Cell::missing();
    t.rows.push_back({Cell::text(variant), Cell::text(backbone), Cell::text(task), Cell::integer(g.episodes),
                      Cell::integer(g.choice.counted), Cell::integer(g.choice.right),
                      pct_or_missing(g.choice, &PickCount::right_pct), pct_or_missing(g.choice, &PickCount::chance_pct),
                      counts_by_option(g.choice.picks), counts_by_option(g.choice.answers), aimed_right,
                      pct_or_missing(g.aim, &PickCount::right_pct), pct_or_missing(g.aim, &PickCount::chance_pct)});
  }
  t.notes = {"chose: episodes that ended with a choice made (the shell game: the first cup lifted or knocked over); "
             "right %: of those, the share that chose the answer (the toy's cup).",
             "chance %: what a choice made without knowing the answer would score with the same leaning on the same "
             "episodes, sum over options of P(choice) x P(answer); the two by-option columns count both, option 0 "
             "first (the shell game: left / middle / right).",
             "aimed: the option nearest the gripper when the episode ended, over every episode (also those that "
             "chose nothing); aim chance % as above."};
  t.validate();
  return t;
}

}  // namespace mvam::eval
