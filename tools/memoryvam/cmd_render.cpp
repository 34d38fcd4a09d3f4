// memoryvam render: run one episode and write it as an MP4 plus a PNG contact sheet (same name, .png) next to it.
#include <filesystem>

#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/collect/varied_speed_expert.h"
#include "memoryvam/core/error.h"
#include "memoryvam/sim/env.h"
#include "memoryvam/sim/expert.h"
#include "memoryvam/sim/image_io.h"
#include "memoryvam/sim/video_writer.h"

namespace mvam::cli {

namespace {

struct RenderArgs {
  std::string task, out, policy = "expert", camera = "both";
  uint64_t seed = 0;
  double speed_min = 1.0;
  int resolution = 128;
  int sheet_frames = 16;
};

// The frame to record for one observation: one camera, or both side by side.
sim::Image frame_of(const sim::Observation& obs, const std::string& camera) {
  const sim::Image agent = sim::Image::from_rgb(obs.agentview_rgb.data(), obs.width, obs.height);
  if (camera == "agentview") return agent;
  const sim::Image eye = sim::Image::from_rgb(obs.eye_in_hand_rgb.data(), obs.width, obs.height);
  if (camera == "eye_in_hand") return eye;
  return sim::contact_sheet({agent, eye}, {/*columns=*/2, /*gap=*/0});
}

void render(const RenderArgs& a) {
  if (a.policy != "expert") throw Error("--policy " + a.policy + ": only 'expert' is available here");
  if (a.camera != "agentview" && a.camera != "eye_in_hand" && a.camera != "both")
    throw Error("--camera " + a.camera + ": use agentview, eye_in_hand or both");
  if (!(a.speed_min > 0.0 && a.speed_min <= 1.0))
    throw Error(fmt::format("--speed-min {}: must be in (0, 1] (1 = full speed)", a.speed_min));
  sim::EnvOptions opts;
  opts.resolution = a.resolution;
  sim::Env env(a.task, opts);
  auto plain = sim::make_expert(a.task);
  collect::VariedSpeedExpert expert(*plain, a.speed_min, a.seed);

  // Run the episode, keeping every frame (reset observation first).
  std::vector<sim::Image> frames;
  frames.push_back(frame_of(env.reset(a.seed), a.camera));
  sim::StepResult r;
  do {
    r = env.step(expert.act(env));
    frames.push_back(frame_of(r.obs, a.camera));
  } while (!r.done);

  // The video at the control rate, then the contact sheet of evenly spaced frames.
  sim::VideoWriterOptions vopts;
  vopts.fps = static_cast<int>(sim::kControlHz);
  sim::VideoWriter video(a.out, frames[0].width, frames[0].height, vopts);
  for (const auto& f : frames) video.add_frame(f);
  video.close();
  std::vector<sim::Image> picked;
  for (int i : sim::evenly_spaced(static_cast<int>(frames.size()), a.sheet_frames)) picked.push_back(frames[i]);
  const std::string sheet = std::filesystem::path(a.out).replace_extension(".png").string();
  sim::write_png(sheet, sim::contact_sheet(picked, {a.camera == "both" ? 4 : 8}));

  fmt::print("{} seed {}: {} ({} / {} subgoals, {} steps)\n", env.task().name, a.seed,
             r.success ? "success" : "failure (" + r.end_reason + ")", r.subgoals_done, r.subgoals_total, env.t());
  fmt::print("wrote {} ({} frames, {}, {} fps) and {} ({} frames)\n", a.out, video.frames_written(),
             video.codec_name(), vopts.fps, sheet, picked.size());
}

}  // namespace

void add_render_command(CLI::App& app) {
  auto args = std::make_shared<RenderArgs>();
  auto* cmd = app.add_subcommand("render", "run one episode and write an MP4 and a PNG contact sheet");
  cmd->add_option("--task", args->task, "task name (see `memoryvam tasks`)")->required();
  cmd->add_option("--seed", args->seed, "episode seed")->capture_default_str()->check(non_negative_number());
  cmd->add_option("--out", args->out, "output .mp4 file (the contact sheet goes to the same name with .png)")
      ->required();
  cmd->add_option("--speed-min", args->speed_min,
                  "the expert's speed range [speed-min, 1], as `collect --speed-min`: with a demonstration's seed, "
                  "replays that demonstration")
      ->capture_default_str();
  cmd->add_option("--policy", args->policy, "who acts: expert")->capture_default_str();
  cmd->add_option("--camera", args->camera, "agentview, eye_in_hand or both (side by side)")->capture_default_str();
  cmd->add_option("--resolution", args->resolution, "camera resolution (square)")->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--sheet-frames", args->sheet_frames, "frames on the contact sheet")->capture_default_str()
      ->check(positive_number());
  cmd->callback([args] { render(*args); });
}

}  // namespace mvam::cli
