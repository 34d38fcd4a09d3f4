// LIBERO-Mem's counters on hand-made predicate sequences (include/memoryvam/sim/success_rule.h).
#include <gtest/gtest.h>

#include "memoryvam/sim/success_rule.h"

namespace mvam::sim {
namespace {

// Feeds `steps` copies of the same predicate vector.
void feed(SuccessRule& r, std::vector<bool> holds, int steps) {
  for (int i = 0; i < steps; ++i) r.update(holds);
}

TEST(SimRules, PlacementThatNeverLeftDoesNotCount) {
  // The object starts on its target and stays there for the whole episode.
  SuccessRule r(1);
  feed(r, {true}, 500);
  EXPECT_EQ(r.satisfied(), 0);
  EXPECT_FALSE(r.complete());
}

TEST(SimRules, LeaveLongEnoughThenReturnCounts) {
  // Defaults: false for > 7 steps arms, true for > 2 steps counts.
  SuccessRule r(1);
  feed(r, {true}, 10);
  feed(r, {false}, 8);
  feed(r, {true}, 2);
  EXPECT_EQ(r.satisfied(), 0) << "held only 2 steps, needs more than 2";
  feed(r, {true}, 1);
  EXPECT_EQ(r.satisfied(), 1);
  EXPECT_TRUE(r.complete());
  EXPECT_DOUBLE_EQ(r.tiered(), 1.0);
}

TEST(SimRules, ShortExcursionDoesNotArm) {
  // Leaving for exactly n_false = 7 steps is not "more than 7".
  SuccessRule r(1);
  feed(r, {false}, 7);
  feed(r, {true}, 20);
  EXPECT_EQ(r.satisfied(), 0);
  // A brief flicker to true resets the false run: 5 + 5 false steps never exceed 7 in a row.
  feed(r, {false}, 5);
  feed(r, {true}, 1);
  feed(r, {false}, 5);
  feed(r, {true}, 20);
  EXPECT_EQ(r.satisfied(), 0);
}

TEST(SimRules, RepeatedSubgoalsCountOncePerExcursion) {
  // bowl x3: the same predicate for every subgoal; each placement needs its own departure.
  SuccessRule r(3);
  feed(r, {true, true, true}, 30);
  feed(r, {false, false, false}, 10);
  feed(r, {true, true, true}, 50);  // one long stay counts once, not three times
  EXPECT_EQ(r.satisfied(), 1);
  feed(r, {false, false, false}, 10);
  feed(r, {true, true, true}, 5);
  EXPECT_EQ(r.satisfied(), 2);
  EXPECT_NEAR(r.tiered(), 2.0 / 3.0, 1e-12);
  feed(r, {false, false, false}, 10);
  feed(r, {true, true, true}, 5);
  EXPECT_EQ(r.satisfied(), 3);
  EXPECT_FALSE(r.failed());
}

TEST(SimRules, OvershootAfterLastSubgoalFails) {
  SuccessRule r(1);
  feed(r, {false}, 10);
  feed(r, {true}, 3);
  ASSERT_TRUE(r.complete());
  // A 2-step wobble is tolerated, a 3-step departure is an overshoot.
  feed(r, {false}, 2);
  feed(r, {true}, 4);
  EXPECT_FALSE(r.failed());
  EXPECT_EQ(r.steps_since_complete(), 6);
  feed(r, {false}, 3);
  EXPECT_TRUE(r.failed());
  EXPECT_EQ(r.failure(), "overshoot");
  // Nothing counts after a failure.
  feed(r, {true}, 10);
  EXPECT_TRUE(r.failed());
}

TEST(SimRules, SwapInWrongOrderFails) {
  // swap2's subgoals: [A on empty plate, B on A's plate, A on B's plate]. Predicates are (A@E, B@PA, A@PB).
  // Wrong order: B -> E, A -> PB, B -> PA. The final state equals the correct one's, but A never sat on E.
  SuccessRule r(3);
  feed(r, {false, false, false}, 20);  // moving B to the empty plate: no predicate of ours holds
  feed(r, {false, false, true}, 20);   // A on B's plate: subgoal 3, but subgoal 1 is pending
  feed(r, {false, true, true}, 20);    // B on A's plate
  EXPECT_EQ(r.satisfied(), 0);
  EXPECT_FALSE(r.complete());
  // The right order completes.
  SuccessRule ok(3);
  feed(ok, {false, false, false}, 10);  // carrying A to E
  feed(ok, {true, false, false}, 10);   // A on E
  EXPECT_EQ(ok.satisfied(), 1);
  feed(ok, {true, false, false}, 10);   // carrying B to PA
  feed(ok, {true, true, false}, 10);    // B on PA
  EXPECT_EQ(ok.satisfied(), 2);
  feed(ok, {false, true, false}, 10);   // carrying A to PB
  feed(ok, {false, true, true}, 10);    // A on PB
  EXPECT_EQ(ok.satisfied(), 3);
}

TEST(SimRules, CustomThresholdsAndBadInput) {
  SuccessRule r(2, {.n_true = 0, .n_false = 0, .n_overshoot = 0});
  r.update({false, false});
  r.update({true, false});
  EXPECT_EQ(r.satisfied(), 1);
  r.update({true, false});  // subgoal 2 pending, its predicate false: arms
  r.update({true, true});
  EXPECT_EQ(r.satisfied(), 2);
  r.update({true, false});
  EXPECT_EQ(r.failure(), "overshoot");
  EXPECT_THROW(r.update({true}), std::exception);
  EXPECT_THROW(SuccessRule(0), std::exception);
}

TEST(SimRules, ExternalFailure) {
  SuccessRule r(1);
  r.fail("wrong_choice");
  EXPECT_TRUE(r.failed());
  EXPECT_EQ(r.failure(), "wrong_choice");
}

}  // namespace
}  // namespace mvam::sim
