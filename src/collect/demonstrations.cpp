#include "memoryvam/collect/demonstrations.h"

#include <chrono>
#include <filesystem>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "memoryvam/collect/varied_speed_expert.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/data/episode.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"

namespace mvam::collect {

namespace {

std::vector<float> to_floats(const double* v, size_t n) { return std::vector<float>(v, v + n); }

// One expert episode, the observation before each action, as the dataset stores it.
data::Episode run_expert_episode(sim::Env& env, sim::Expert& expert, double speed_min, uint64_t seed, bool* success) {
  const auto& spec = env.task();
  sim::Observation obs = env.reset(seed);
  data::EpisodeBuilder builder(spec.name, spec.instruction, seed, obs.height, obs.width,
                               static_cast<int64_t>(obs.joint_states.size()));
  VariedSpeedExpert actor(expert, speed_min, seed);
  sim::StepResult r;
  do {
    const sim::Action a = actor.act(env);
    r = env.step(a);
    data::StepRecord s;
    s.agentview_rgb = obs.agentview_rgb.data();
    s.eye_in_hand_rgb = obs.eye_in_hand_rgb.data();
    s.ee_pos = to_floats(obs.ee_pos.data(), 3);
    s.ee_ori = to_floats(obs.ee_ori.data(), 3);
    s.gripper_states = to_floats(obs.gripper_states.data(), 2);
    s.joint_states = to_floats(obs.joint_states.data(), obs.joint_states.size());
    s.action.assign(a.begin(), a.end());
    s.reward = static_cast<float>(r.reward);
    s.done = r.done;
    s.subgoal_progress = r.subgoals_done;
    builder.add_step(s);
    obs = std::move(r.obs);
  } while (!r.done);
  *success = r.success;
  return builder.finish(r.success);
}

}  // namespace

CollectSummary collect_demonstrations(const std::string& task, const std::string& out_path, const CollectOptions& o) {
  if (o.episodes < 1) throw Error("collect: episodes must be >= 1, got " + std::to_string(o.episodes));
  VariedSpeedExpert::validate(o.speed_min);  // before the file is opened
  const auto& spec = sim::find_task(task);
  sim::EnvOptions env_opts;
  env_opts.resolution = o.resolution;
  sim::Env env(spec.name, env_opts);
  auto expert = sim::make_expert(spec.name);
  data::DatasetWriterOptions wopts;
  wopts.image_compression = o.compression;
  wopts.env_args_json = fmt::format(R"({{"type": 1, "env_name": "memoryvam/{}", "env_kwargs": {{"camera_heights": {}, )"
                                    R"("camera_widths": {}, "control_freq": {}}}}})",
                                    spec.name, o.resolution, o.resolution, sim::kControlHz);
  data::DatasetWriter writer(out_path, wopts);

  // Keep drawing seeds until enough successes are written, within a bounded number of attempts.
  const int64_t max_attempts = 2 * o.episodes + 10;
  CollectSummary s;
  core::Progress bar("collect " + spec.name, o.episodes, "ep");
  const auto start = std::chrono::steady_clock::now();
  data::Episode last;
  while (writer.num_demos() < o.episodes) {
    if (s.attempts >= max_attempts)
      throw Error(fmt::format("collect {}: the expert failed {} of {} episodes; giving up (fix the expert or keep "
                              "failed episodes)", spec.name, s.attempts - s.successes, s.attempts));
    const uint64_t seed =
        core::derive_seed(o.seed, fmt::format("collect/{}/{}", spec.name, s.attempts)) | kCollectionSeedBit;
    ++s.attempts;
    bool ok = false;
    data::Episode ep = run_expert_episode(env, *expert, o.speed_min, seed, &ok);
    s.successes += ok ? 1 : 0;
    if (!ok && !o.keep_failed) {
      spdlog::debug("collect {}: expert failed on seed {} ({} steps); dropped", spec.name, seed, ep.length());
      continue;
    }
    s.steps += ep.length();
    writer.write(ep);
    last = std::move(ep);
    bar.update(1, fmt::format("expert success {}/{}", s.successes, s.attempts));
  }
  writer.close();
  bar.finish();
  s.written = writer.num_demos();

  // Self-check: the last episode must read back from the finished file exactly as it was written.
  const data::DatasetReader reader(out_path);
  if (reader.size() != s.written || !data::episodes_equal(reader.read(reader.size() - 1), last))
    throw Error(out_path + ": read-back check failed: the last episode differs from what was written");
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  s.megabytes = static_cast<double>(std::filesystem::file_size(out_path)) / 1e6;
  return s;
}

}  // namespace mvam::collect
