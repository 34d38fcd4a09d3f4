// Simulator throughput: physics steps/s, rendered frames/s at 64/128/256, and whole expert episodes.
//   cmake -S . -B build/bench -G Ninja -DCMAKE_BUILD_TYPE=Release -DMVAM_BUILD_BENCH=ON
//   cmake --build build/bench -j1 --target mvam_sim_bench && build/bench/bin/mvam_sim_bench
#include <benchmark/benchmark.h>

#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"

namespace {

using mvam::sim::Env;
using mvam::sim::EnvOptions;

const char* const kTasks[] = {"bowl_plate", "rot3", "cheese_basket", "shell_game"};

EnvOptions options(int resolution, bool agentview, bool eye) {
  EnvOptions o;
  o.resolution = resolution;
  o.render_agentview = agentview;
  o.render_eye_in_hand = eye;
  o.success_hold_steps = -1;
  o.max_steps = 1 << 30;
  return o;
}

// Physics only: env steps with an idle action and no rendering.
void BM_Physics(benchmark::State& state) {
  const std::string task = kTasks[state.range(0)];
  Env env(task, options(64, false, false));
  env.reset(0);
  const mvam::sim::Action idle{0, 0, 0, 0, 0, 0, -1};
  for (auto _ : state) benchmark::DoNotOptimize(env.step(idle).obs.ee_pos[0]);
  state.SetLabel(task);
  state.counters["env_steps/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["physics_steps/s"] = benchmark::Counter(
      double(state.iterations()) * mvam::sim::kPhysicsStepsPerControl, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Physics)->DenseRange(0, 3)->Unit(benchmark::kMillisecond)->UseRealTime();

// One agent-view frame (render + read back + flip), shadows off, at 64 / 128 / 256.
void BM_Render(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  Env env("rot3", options(n, true, false));
  env.reset(0);
  for (auto _ : state) benchmark::DoNotOptimize(env.observe().agentview_rgb.data());
  state.counters["frames/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Render)->Arg(64)->Arg(128)->Arg(256)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same with shadow maps on, for the ratio.
void BM_RenderShadows(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  EnvOptions o = options(n, true, false);
  o.shadows = true;
  Env env("rot3", o);
  env.reset(0);
  for (auto _ : state) benchmark::DoNotOptimize(env.observe().agentview_rgb.data());
  state.counters["frames/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_RenderShadows)->Arg(128)->Unit(benchmark::kMillisecond)->UseRealTime();

// A whole expert episode with both cameras at 128x128 (what `collect` does per episode, without writing).
void BM_ExpertEpisode(benchmark::State& state) {
  const std::string task = kTasks[state.range(0)];
  EnvOptions o;
  o.resolution = 128;
  Env env(task, o);
  auto expert = mvam::sim::make_expert(task);
  uint64_t seed = 0, steps = 0;
  for (auto _ : state) {
    env.reset(seed++);
    while (!env.step(expert->act(env)).done) {
    }
    steps += env.t();
  }
  state.SetLabel(task);
  state.counters["episodes/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["steps/episode"] = double(steps) / state.iterations();
  state.counters["env_steps/s"] = benchmark::Counter(double(steps), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ExpertEpisode)->DenseRange(0, 3)->Unit(benchmark::kMillisecond)->Iterations(5)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
