// memoryvam collect: run a task's scripted expert in the simulator and write the episodes as a LIBERO-layout HDF5.
//
// Failed expert episodes are dropped by default (a demonstration set should only show successes, like LIBERO's
// human demos) and collection continues with further seeds until --episodes successes are written; the summary
// reports how many were dropped. --keep-failed writes them too (attribute success = 0).
#include <chrono>
#include <filesystem>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/data/episode.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"

namespace mvam::cli {

namespace {

struct CollectArgs {
  std::string task, out;
  int64_t episodes = 50;
  uint64_t seed = 0;
  int resolution = 128;
  int compression = 4;
  bool keep_failed = false;
};

std::vector<float> to_floats(const double* v, size_t n) { return std::vector<float>(v, v + n); }

// One expert episode, observation before each action, as the dataset stores it.
data::Episode run_expert_episode(sim::Env& env, sim::Expert& expert, uint64_t seed, bool* success) {
  const auto& spec = env.task();
  sim::Observation obs = env.reset(seed);
  data::EpisodeBuilder builder(spec.name, spec.instruction, seed, obs.height, obs.width,
                               static_cast<int64_t>(obs.joint_states.size()));
  sim::StepResult r;
  do {
    const sim::Action a = expert.act(env);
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

void collect(const CollectArgs& a) {
  if (a.episodes < 1) throw Error("--episodes must be >= 1");
  const auto& spec = sim::find_task(a.task);
  sim::EnvOptions opts;
  opts.resolution = a.resolution;
  sim::Env env(spec.name, opts);
  auto expert = sim::make_expert(spec.name);
  data::DatasetWriterOptions wopts;
  wopts.image_compression = a.compression;
  wopts.env_args_json = fmt::format(R"({{"type": 1, "env_name": "memoryvam/{}", "env_kwargs": {{"camera_heights": {}, )"
                                    R"("camera_widths": {}, "control_freq": {}}}}})",
                                    spec.name, a.resolution, a.resolution, sim::kControlHz);
  data::DatasetWriter writer(a.out, wopts);

  // Seeds per episode are derived from --seed and the task, so they never coincide with evaluation seeds.
  const int64_t max_attempts = 2 * a.episodes + 10;
  int64_t attempts = 0, successes = 0, dropped = 0, steps = 0;
  core::Progress bar("collect " + spec.name, a.episodes, "ep");
  const auto start = std::chrono::steady_clock::now();
  data::Episode last;
  while (writer.num_demos() < a.episodes) {
    if (attempts >= max_attempts)
      throw Error(fmt::format("collect {}: the expert failed {} of {} episodes; giving up (fix the expert or pass "
                              "--keep-failed)", spec.name, dropped, attempts));
    const uint64_t seed = core::derive_seed(a.seed, fmt::format("collect/{}/{}", spec.name, attempts));
    ++attempts;
    bool ok = false;
    data::Episode ep = run_expert_episode(env, *expert, seed, &ok);
    successes += ok ? 1 : 0;
    if (!ok && !a.keep_failed) {
      ++dropped;
      spdlog::debug("collect {}: expert failed on seed {} ({} steps); dropped", spec.name, seed, ep.length());
      continue;
    }
    steps += ep.length();
    writer.write(ep);
    last = std::move(ep);
    bar.update(1, fmt::format("expert success {}/{}", successes, attempts));
  }
  writer.close();
  bar.finish();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  // Self-check: the last episode must read back from the finished file exactly as it was written.
  const data::DatasetReader reader(a.out);
  if (reader.size() != writer.num_demos() || !data::episodes_equal(reader.read(reader.size() - 1), last))
    throw Error(a.out + ": read-back check failed: the last episode differs from what was written");

  // Summary: expert success over every attempt, throughput, and file size.
  const double mb = static_cast<double>(std::filesystem::file_size(a.out)) / 1e6;
  fmt::print("wrote {} episodes ({} steps, {:.1f} steps/episode) to {}\n", writer.num_demos(), steps,
             static_cast<double>(steps) / static_cast<double>(writer.num_demos()), a.out);
  fmt::print("expert success {}/{} ({:.1f}%); {} failed episode(s) {}\n", successes, attempts,
             100.0 * static_cast<double>(successes) / static_cast<double>(attempts), attempts - successes,
             a.keep_failed ? "kept (success = 0)" : "dropped");
  fmt::print("{:.2f} s: {:.3f} episodes/s, {:.1f} steps/s; {:.2f} MB, {:.3f} MB/episode\n", secs,
             static_cast<double>(attempts) / secs, static_cast<double>(steps) / secs, mb,
             mb / static_cast<double>(writer.num_demos()));
}

}  // namespace

void add_collect_command(CLI::App& app) {
  auto args = std::make_shared<CollectArgs>();
  auto* cmd = app.add_subcommand("collect", "run a task's scripted expert and write a LIBERO-layout HDF5 dataset");
  cmd->add_option("--task", args->task, "task name (see `memoryvam tasks`)")->required();
  cmd->add_option("--episodes", args->episodes, "successful episodes to write")->capture_default_str();
  cmd->add_option("--out", args->out, "output .hdf5 file")->required();
  cmd->add_option("--seed", args->seed, "base seed; episode seeds are derived from it")->capture_default_str();
  cmd->add_option("--resolution", args->resolution, "camera resolution (square)")->capture_default_str();
  cmd->add_option("--compression", args->compression, "gzip level 0-9 for images")->capture_default_str();
  cmd->add_flag("--keep-failed", args->keep_failed, "also write episodes the expert failed (success = 0)");
  cmd->callback([args] { collect(*args); });
}

}  // namespace mvam::cli
