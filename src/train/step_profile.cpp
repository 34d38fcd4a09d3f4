#include "memoryvam/train/step_profile.h"

#include <ATen/record_function.h>

#include <algorithm>
#include <chrono>
#include <memory>
#include <vector>

#include <torch/torch.h>

#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/op_census.h"

namespace mvam::train {

namespace {

using Clock = std::chrono::steady_clock;

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// Scope time of the current step, filled by the RecordFunction callbacks on this thread.
thread_local std::map<std::string, double>* t_scopes = nullptr;
// The GPU the step runs on, if any: each scope boundary waits for its kernels, so a scope times its work rather
// than its launches (a profiling run may serialise the GPU; a training run has no callbacks).
thread_local const c10::Device* t_gpu = nullptr;

struct ScopeStart : at::ObserverContext {
  Clock::time_point t0;
};

std::unique_ptr<at::ObserverContext> on_start(const at::RecordFunction&) {
  if (t_gpu) core::synchronize(*t_gpu);
  auto ctx = std::make_unique<ScopeStart>();
  ctx->t0 = Clock::now();
  return ctx;
}

void on_end(const at::RecordFunction& fn, at::ObserverContext* ctx) {
  if (!t_scopes || !ctx) return;
  if (t_gpu) core::synchronize(*t_gpu);
  (*t_scopes)[fn.name()] += ms_between(static_cast<ScopeStart*>(ctx)->t0, Clock::now());
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

StepProfile profile_steps(TrainTask& task, GroupedOptimizer& optimizer, int64_t steps, int64_t warmup) {
  if (steps < 1 || warmup < 0) throw Error("profile_steps: steps must be >= 1 and warmup >= 0");
  StepProfile p;
  p.steps = steps;
  // FLOPs of one forward, counted before the timed steps (the profiler would distort them).
  c10::Device device(c10::kCPU);
  p.forward_gflop = core::count_flops([&] { device = task.compute_loss(0).loss.device(); }) / 1e9;

  std::vector<double> forward, backward, opt, total;
  std::map<std::string, std::vector<double>> components;
  const auto handle =
      at::addThreadLocalCallback(at::RecordFunctionCallback(on_start, on_end).scopes({at::RecordScope::USER_SCOPE}));
  try {
    for (int64_t s = 0; s < warmup + steps; ++s) {
      std::map<std::string, double> scopes;
      t_scopes = &scopes;
      t_gpu = device.is_cuda() ? &device : nullptr;
      const auto t0 = Clock::now();
      optimizer.zero_grad();
      const StepOutput out = task.compute_loss(s);
      // On a GPU each phase's kernels finish before its clock is read.
      core::synchronize(device);
      const auto t1 = Clock::now();
      t_scopes = nullptr;
      t_gpu = nullptr;
      out.loss.backward();
      core::synchronize(device);
      const auto t2 = Clock::now();
      optimizer.step(s);
      task.after_step(s);
      core::synchronize(device);
      const auto t3 = Clock::now();
      if (s < warmup) continue;
      p.samples = out.samples;
      forward.push_back(ms_between(t0, t1));
      backward.push_back(ms_between(t1, t2));
      opt.push_back(ms_between(t2, t3));
      total.push_back(ms_between(t0, t3));
      double inside = 0;
      for (const auto& [name, ms] : scopes) {
        components[name].push_back(ms);
        inside += ms;
      }
      components["other"].push_back(std::max(0.0, ms_between(t0, t1) - inside));
    }
  } catch (...) {
    t_scopes = nullptr;
    t_gpu = nullptr;
    at::removeCallback(handle);
    throw;
  }
  at::removeCallback(handle);
  p.forward_ms = median(forward);
  p.backward_ms = median(backward);
  p.optimizer_ms = median(opt);
  p.step_ms = median(total);
  for (const auto& [name, v] : components) p.components[name] = median(v);
  p.forward_gflops = p.forward_ms > 0 ? p.forward_gflop / (p.forward_ms / 1e3) : 0.0;
  return p;
}

}  // namespace mvam::train
