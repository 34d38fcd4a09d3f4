#pragma once
// A task's scripted expert at varied speeds (CollectOptions::speed_min, `collect --speed-min`): from the first step
// and again at every change of the grip command (one speed from a release to the next grasp and from a grasp to the
// next release), the motion is scaled by s ~ U[speed_min, 1]. The expert corrects from the state it reaches, so it
// still arrives, later; the recorded action is the motion executed. Speeds are drawn from the episode's seed, so
// the same (seed, speed_min) replays a collected demonstration step for step (`memoryvam render --speed-min`).
//
//   auto expert = mvam::sim::make_expert("bowl_x3");
//   mvam::collect::VariedSpeedExpert actor(*expert, /*speed_min=*/0.4, seed);
//   env.reset(seed);  do { r = env.step(actor.act(env)); } while (!r.done);
#include <cstdint>
#include <random>

#include "memoryvam/sim/expert.h"

namespace mvam::collect {

class VariedSpeedExpert : public sim::Expert {
 public:
  /// `expert` must outlive this object. Throws mvam::Error for speed_min outside (0, 1] (1 = the expert as it is).
  VariedSpeedExpert(sim::Expert& expert, double speed_min, uint64_t episode_seed);
  /// Throws mvam::Error unless speed_min is in (0, 1]: for callers that check before they write anything.
  static void validate(double speed_min);
  sim::Action act(const sim::Env& env) override;

 private:
  sim::Expert& expert_;
  double speed_min_;
  std::mt19937_64 rng_;
  double speed_ = 1.0;
  float grip_ = 0.0f;  // no command yet: the first one (±1) draws the first speed
};

}  // namespace mvam::collect
