#pragma once
// The choice table: on tasks whose episodes end in a choice (the shell game's cup, metrics::EpisodeResult's
// task_facts "answer" and "choice"), how often each model chose, chose right, and what chance would give.
//
//   auto t = mvam::eval::choice_table(episodes);    // one row per (variant, backbone, task) with choice facts
//   if (!t.rows.empty()) mvam::eval::write_table(t, out_dir, "choices");
//
// "Chance" is what a choice made without knowing the answer would score with the same leaning on the same
// episodes: the sum over options s of P(choice = s) · P(answer = s), both shares taken over the episodes counted.
// It, not one third, is the bar a memoryless policy that favours one cup clears on seeds whose answers are uneven.
#include <vector>

#include "memoryvam/eval/table.h"
#include "memoryvam/metrics/episode_result.h"

namespace mvam::eval {

/// One row per (variant, backbone, task) whose episodes carry "answer" and "choice" facts, in first-seen order:
/// episodes; chose (choice >= 0); right (choice == answer) as a count and as % of the choices; chance % of the
/// choices; the choices and their answers counted by option ("11 / 12 / 21", option 0 first); and, where the
/// episodes carry "aim" (the option nearest the gripper at the end), the same for the aim over every episode.
/// Episodes without the facts are skipped; no such episode gives a table without rows.
Table choice_table(const std::vector<metrics::EpisodeResult>& episodes);

}  // namespace mvam::eval
