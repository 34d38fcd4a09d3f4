#include "memoryvam/collect/varied_speed_expert.h"

#include <fmt/format.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"

namespace mvam::collect {

VariedSpeedExpert::VariedSpeedExpert(sim::Expert& expert, double speed_min, uint64_t episode_seed)
    : expert_(expert), speed_min_(speed_min), rng_(core::derive_seed(episode_seed, "rhythm")) {
  validate(speed_min);
}

void VariedSpeedExpert::validate(double speed_min) {
  if (!(speed_min > 0.0 && speed_min <= 1.0))
    throw Error(fmt::format("speed_min must be in (0, 1] (1 = full speed), got {}", speed_min));
}

sim::Action VariedSpeedExpert::act(const sim::Env& env) {
  sim::Action a = expert_.act(env);
  if (speed_min_ >= 1.0) return a;
  if (a[6] != grip_) speed_ = std::uniform_real_distribution<double>(speed_min_, 1.0)(rng_);
  grip_ = a[6];
  for (int i = 0; i < 3; ++i) a[i] = static_cast<float>(a[i] * speed_);
  return a;
}

}  // namespace mvam::collect
