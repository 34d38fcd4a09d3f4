// memoryvam collect: run a task's scripted expert in the simulator and write the episodes as a LIBERO-layout HDF5
// (collect/demonstrations.h does the work).
#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/collect/demonstrations.h"

namespace mvam::cli {

void add_collect_command(CLI::App& app) {
  struct Args {
    std::string task, out;
    collect::CollectOptions options;
  };
  auto a = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("collect", "run a task's scripted expert and write a LIBERO-layout HDF5 dataset");
  cmd->add_option("--task", a->task, "task name (see `memoryvam tasks`)")->required();
  cmd->add_option("--episodes", a->options.episodes, "successful episodes to write")->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--out", a->out, "output .hdf5 file")->required();
  cmd->add_option("--seed", a->options.seed, "base seed; episode seeds are derived from it")->capture_default_str()
      ->check(non_negative_number());
  cmd->add_option("--resolution", a->options.resolution, "camera resolution (square)")->capture_default_str()
      ->check(positive_number());
  cmd->add_option("--compression", a->options.compression, "gzip level 0-9 for images")->capture_default_str()
      ->check(CLI::Range(0, 9));
  cmd->add_option("--speed-min", a->options.speed_min,
                  "each stretch between grip changes moves at a speed drawn from [speed-min, 1] (varies the rhythm)")
      ->capture_default_str()->check(positive_number());  // above 1: refused by collect_demonstrations
  cmd->add_flag("--keep-failed", a->options.keep_failed, "also write episodes the expert failed (success = 0)");
  cmd->callback([a] {
    const auto s = collect::collect_demonstrations(a->task, a->out, a->options);
    // Summary: expert success over every attempt, throughput, and file size.
    fmt::print("wrote {} episodes ({} steps, {:.1f} steps/episode) to {}\n", s.written, s.steps,
               double(s.steps) / double(s.written), a->out);
    fmt::print("expert success {}/{} ({:.1f}%); {} failed episode(s) {}\n", s.successes, s.attempts,
               100.0 * s.expert_success_rate(), s.attempts - s.successes,
               a->options.keep_failed ? "kept (success = 0)" : "dropped");
    fmt::print("{:.2f} s: {:.3f} episodes/s, {:.1f} steps/s; {:.2f} MB, {:.3f} MB/episode\n", s.seconds,
               double(s.attempts) / s.seconds, double(s.steps) / s.seconds, s.megabytes,
               s.megabytes / double(s.written));
  });
}

}  // namespace mvam::cli
