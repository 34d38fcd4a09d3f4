#include "memoryvam/eval/served_rollout.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <thread>

#include "memoryvam/core/error.h"
#include "memoryvam/sim/env.h"

namespace mvam::eval {

namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

// The robot's side of one step: what the server's observation map carries.
serve::wire::ObservationMessage frame_of(const sim::Observation& obs, const std::string& instruction) {
  serve::wire::ObservationMessage m;
  m.has_observation = true;
  m.image_height = obs.height;
  m.image_width = obs.width;
  m.image = obs.agentview_rgb;
  for (double v : obs.ee_pos) m.state.push_back(static_cast<float>(v));
  for (double v : obs.ee_ori) m.state.push_back(static_cast<float>(v));
  for (double v : obs.gripper_states) m.state.push_back(static_cast<float>(v));
  m.prompt = instruction;
  return m;
}

struct Latencies {
  std::vector<double> infer_ms, observe_ms;
};

// One episode over an open connection, with eval::run_rollouts' stop rules (policy::ActionChunker's order: the
// gate is read on the step of the replan that fires it, before that step's action; t_max after the action).
metrics::EpisodeResult run_episode(serve::PolicyClient& client, sim::Env& env, uint64_t seed,
                                   const ServedRolloutOptions& o, Latencies& lat) {
  const auto& meta = client.metadata();
  client.reset();
  sim::Observation obs = env.reset(seed);
  metrics::EpisodeResult r;
  r.task = env.task().name;
  r.seed = seed;
  r.variant = o.variant;
  r.backbone = o.backbone;
  r.subgoals_total = env.task().goal_length;
  const int64_t horizon = env.max_steps();
  std::vector<float> chunk;
  double q = 0.0;
  int64_t since_plan = 0;
  for (int64_t t = 0;; ++t) {
    const auto message = frame_of(obs, env.task().instruction);
    bool replanned = false;
    const auto t0 = Clock::now();
    if (chunk.empty() || since_plan >= meta.replan_every) {
      const serve::wire::PolicyReply reply = client.infer(message);
      lat.infer_ms.push_back(ms_since(t0));
      chunk = reply.actions;
      q = reply.completion;
      since_plan = 0;
      replanned = true;
    } else {
      client.observe(message);
      lat.observe_ms.push_back(ms_since(t0));
    }
    r.gate_trace.push_back(q);
    sim::Action a{};
    std::copy_n(chunk.begin() + since_plan * meta.action_dim, 7, a.begin());
    ++since_plan;
    if (replanned && meta.has_memory && q >= meta.tau) {
      r.end_reason = metrics::EndReason::kGate;
      break;
    }
    const sim::StepResult s = env.step(a);
    obs = s.obs;
    r.steps = env.t();
    r.subgoals_done = s.subgoals_done;
    r.success = s.success;
    if (r.completion_step < 0 && s.subgoals_done == s.subgoals_total) r.completion_step = env.t();
    if (s.done) {
      r.end_reason = metrics::env_end_reason(s.end_reason);
      r.env_reason = s.end_reason;
      break;
    }
    if (t + 1 >= horizon) {
      r.end_reason = metrics::EndReason::kTMax;
      break;
    }
  }
  r.task_facts = env.task_facts();
  return r;
}

}  // namespace

double quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const auto rank = static_cast<size_t>(std::ceil(q * static_cast<double>(values.size())));
  return values[std::min(values.size() - 1, rank > 0 ? rank - 1 : 0)];
}

ServedRolloutResult run_served_rollouts(const std::string& task, const ServedRolloutOptions& o) {
  if (o.clients < 1) throw Error("served rollouts: clients must be at least 1");
  if (o.episodes < 1) throw Error("served rollouts: episodes must be at least 1");
  ServedRolloutResult out;
  out.episodes.resize(static_cast<size_t>(o.episodes));
  std::vector<Latencies> lat(static_cast<size_t>(o.clients));
  std::vector<std::string> errors(static_cast<size_t>(o.clients));
  const auto t0 = Clock::now();
  std::vector<std::thread> threads;
  for (int64_t c = 0; c < o.clients; ++c)
    threads.emplace_back([&, c] {
      try {
        serve::PolicyClient client(o.client);
        const auto& meta = client.metadata();
        if (meta.action_dim != 7) throw Error("served rollouts: the server's action_dim is " + std::to_string(meta.action_dim) + ", membench needs 7");
        if (meta.image_height != meta.image_width)
          throw Error("served rollouts: membench renders square frames; the server wants " +
                      std::to_string(meta.image_height) + "x" + std::to_string(meta.image_width));
        sim::EnvOptions env_opts;
        env_opts.resolution = static_cast<int>(meta.image_height);
        env_opts.render_eye_in_hand = false;
        env_opts.success_hold_steps = -1;  // the policy decides when to stop, as in eval::run_rollouts
        env_opts.max_steps = static_cast<int>(o.max_steps);
        sim::Env env(task, env_opts);
        for (int64_t i = c; i < o.episodes; i += o.clients)
          out.episodes[static_cast<size_t>(i)] =
              run_episode(client, env, static_cast<uint64_t>(o.seed_base + i), o, lat[static_cast<size_t>(c)]);
      } catch (const std::exception& e) {
        errors[static_cast<size_t>(c)] = e.what();
      }
    });
  for (auto& t : threads) t.join();
  out.wall_s = ms_since(t0) / 1000.0;
  for (int64_t c = 0; c < o.clients; ++c) {
    if (!errors[static_cast<size_t>(c)].empty())
      throw Error("served rollouts: client " + std::to_string(c) + ": " + errors[static_cast<size_t>(c)]);
    const auto& l = lat[static_cast<size_t>(c)];
    out.infer_ms.insert(out.infer_ms.end(), l.infer_ms.begin(), l.infer_ms.end());
    out.observe_ms.insert(out.observe_ms.end(), l.observe_ms.begin(), l.observe_ms.end());
  }
  out.frames = static_cast<int64_t>(out.infer_ms.size() + out.observe_ms.size());
  return out;
}

}  // namespace mvam::eval
