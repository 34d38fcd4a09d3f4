#include "memoryvam/eval/rollout.h"

#include <algorithm>
#include <cstring>
#include <memory>

#include <fmt/format.h>
#include <torch/torch.h>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/policy/action_chunker.h"
#include "memoryvam/sim/env.h"
#include "memoryvam/sim/video_writer.h"
#include "memoryvam/train/gate_refine.h"

namespace mvam::eval {

policy::PolicyObservation to_policy_observation(const sim::Observation& obs) {
  policy::PolicyObservation p;
  p.agentview_rgb = torch::from_blob(const_cast<uint8_t*>(obs.agentview_rgb.data()), {obs.height, obs.width, 3},
                                     torch::kUInt8)
                        .clone();
  std::vector<float> proprio;
  for (double v : obs.ee_pos) proprio.push_back(static_cast<float>(v));
  for (double v : obs.ee_ori) proprio.push_back(static_cast<float>(v));
  for (double v : obs.gripper_states) proprio.push_back(static_cast<float>(v));
  p.proprio = torch::tensor(proprio);
  return p;
}

namespace {

// One batch of lockstep episodes: seeds [first, first + n).
void run_batch(policy::Policy& policy, const std::string& task, const RolloutOptions& o, int64_t first, int64_t n,
               std::vector<metrics::EpisodeResult>& out, std::vector<at::Tensor>* frames, train::GateRollouts* gate,
               core::Progress& bar) {
  sim::EnvOptions env_opts;
  env_opts.resolution = static_cast<int>(policy.processor().options().image_height());
  env_opts.render_eye_in_hand = false;
  // The policy decides when to stop (Cue Gate); the env only ends an episode on failure or at t_max, unless the
  // oracle ends it the moment its last subgoal counts. Gate-refinement rollouts have neither stop.
  env_opts.success_hold_steps = o.oracle_stop ? 0 : -1;
  env_opts.max_steps = static_cast<int>(o.max_steps);
  std::vector<sim::Env> envs;
  std::vector<sim::Observation> obs;
  std::vector<metrics::EpisodeResult> res(n);
  std::vector<bool> finished(n, false);
  std::vector<std::unique_ptr<sim::VideoWriter>> videos(n);
  std::vector<std::vector<at::Tensor>> kept(n);
  for (int64_t b = 0; b < n; ++b) {
    envs.emplace_back(task, env_opts);
    obs.push_back(envs[b].reset(o.seed_base + first + b));
    if (frames) kept[b].push_back(to_policy_observation(obs[b]).agentview_rgb);
    auto& r = res[b];
    r.task = task;
    r.seed = o.seed_base + first + b;
    r.variant = o.variant;
    r.backbone = o.backbone;
    r.subgoals_total = envs[b].task().goal_length;
    if (!o.video_dir.empty() && first + b < o.videos) {
      core::make_dirs(o.video_dir);
      sim::VideoWriterOptions video;
      video.fps = static_cast<int>(sim::kControlHz);
      videos[b] = std::make_unique<sim::VideoWriter>(
          fmt::format("{}/{}_{}_{}_seed{}.mp4", o.video_dir, task, o.backbone, o.variant, r.seed), obs[b].width,
          obs[b].height, video);
      videos[b]->add_frame(obs[b].agentview_rgb.data());
    }
  }
  const int64_t horizon = envs[0].max_steps();
  const std::vector<std::string> instructions(n, envs[0].task().instruction);
  policy::ActionChunker chunker(policy, n, horizon, /*replan_every=*/0, /*gate_stops=*/o.gate_stops && !o.oracle_stop);
  std::vector<int64_t> gate_episode(n);
  if (gate)
    for (int64_t b = 0; b < n; ++b) {
      gate_episode[b] = static_cast<int64_t>(gate->episodes.size());
      gate->episodes.push_back({task, res[b].seed, false});
    }
  chunker.compute_stopped(o.compute_ended);
  chunker.reset();

  // Lockstep: every environment gets an observation each step; finished ones keep their last frame (and cost no
  // policy compute: the chunker plans for the running ones only).
  std::vector<policy::PolicyObservation> pobs(n);
  while (std::find(finished.begin(), finished.end(), false) != finished.end()) {
    for (int64_t b = 0; b < n; ++b)
      if (!finished[b]) pobs[b] = to_policy_observation(obs[b]);
    const policy::ChunkStep step = chunker.step(pobs, instructions);
    // What the gate read at this replan and whether the task was complete in the frame it read.
    if (gate && step.replanned)
      for (int64_t b = 0; b < n; ++b)
        if (!finished[b]) gate->add(step.gate_inputs, b, res[b].success, res[b].subgoals_done, gate_episode[b]);
    for (int64_t b = 0; b < n; ++b) {
      if (finished[b]) continue;
      auto& r = res[b];
      // The gate stops the episode before this step's action (never under the oracle stop: the chunker is told);
      // the step budget after it (the chunker marks the step that reaches t_max, whose action is still executed).
      if (step.reason[b] == policy::StopReason::kGate) {
        r.end_reason = metrics::EndReason::kGate;
        finished[b] = true;
        continue;
      }
      sim::Action a{};
      const at::Tensor row = step.actions[b].to(torch::kFloat).contiguous();
      std::memcpy(a.data(), row.data_ptr<float>(), sizeof(float) * 7);
      const sim::StepResult s = envs[b].step(a);
      obs[b] = s.obs;
      r.steps = envs[b].t();
      r.subgoals_done = s.subgoals_done;
      r.success = s.success;
      if (r.completion_step < 0 && s.subgoals_done == s.subgoals_total) r.completion_step = envs[b].t();
      if (videos[b]) videos[b]->add_frame(s.obs.agentview_rgb.data());
      if (frames) kept[b].push_back(to_policy_observation(s.obs).agentview_rgb);
      if (s.done) {
        r.end_reason = metrics::env_end_reason(s.end_reason);
        r.env_reason = s.end_reason;
        finished[b] = true;
        chunker.end(b);
      } else if (step.reason[b] == policy::StopReason::kMaxSteps) {
        r.end_reason = metrics::EndReason::kTMax;
        finished[b] = true;
      }
    }
    bar.update(0, fmt::format("{} step {}/{}", task, chunker.steps(), horizon));
  }
  for (int64_t b = 0; b < n; ++b) {
    // q at every decision the episode took, as the served rollouts record it: one per executed action, plus the
    // one that fired when the gate stopped it (the chunker's trace goes on, unread, after an episode ended).
    const auto& trace = chunker.gate_trace(b);
    const int64_t decisions = res[b].steps + (res[b].end_reason == metrics::EndReason::kGate ? 1 : 0);
    res[b].gate_trace.assign(trace.begin(),
                             trace.begin() + std::min<int64_t>(static_cast<int64_t>(trace.size()), decisions));
    // A finished episode's env is never stepped again, so its facts are those of the step that ended it.
    res[b].task_facts = envs[b].task_facts();
    if (videos[b]) videos[b]->close();
    if (frames) frames->push_back(torch::stack(kept[b]));
    if (gate) gate->episodes[gate_episode[b]].success_at_end = res[b].success;
    out.push_back(std::move(res[b]));
  }
  bar.update(n);
}

}  // namespace

std::vector<metrics::EpisodeResult> run_rollouts(policy::Policy& policy, const std::string& task,
                                                 const RolloutOptions& o, std::vector<at::Tensor>* frames,
                                                 train::GateRollouts* gate) {
  if (o.episodes <= 0) throw Error("run_rollouts: episodes must be positive, got " + std::to_string(o.episodes));
  const int64_t per_batch = o.num_envs > 0 ? std::min(o.num_envs, o.episodes) : o.episodes;
  std::vector<metrics::EpisodeResult> out;
  core::Progress bar(fmt::format("eval {} {}/{}", task, o.backbone, o.variant), o.episodes, "ep");
  for (int64_t first = 0; first < o.episodes; first += per_batch)
    run_batch(policy, task, o, first, std::min(per_batch, o.episodes - first), out, frames, gate, bar);
  bar.finish();
  return out;
}

}  // namespace mvam::eval
