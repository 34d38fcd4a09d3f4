// memoryvam doctor: what this process actually runs on, and whether it is fit to train.
#include <cstdio>

#include <fmt/format.h>

#include "commands.h"
#include "memoryvam/backbone/clip_encoders.h"
#include "memoryvam/core/allocator.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/matmul_peak.h"
#include "memoryvam/core/system_info.h"
#include "memoryvam/data/hdf5_dataset.h"
#ifdef MVAM_WITH_SIM
#include "memoryvam/sim/env.h"
#include "memoryvam/sim/gl_context.h"
#endif

namespace mvam::cli {

void add_doctor_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("doctor", "report libtorch, BLAS, threads, MuJoCo, HDF5, headless GL, CUDA and the "
                                           "preset's encoder files");
  auto opts = std::make_shared<PresetOptions>();
  opts->add_to(cmd);
  cmd->callback([opts] {
    const auto s = core::system_info();
    int problems = 0;
    auto row = [](const std::string& k, const std::string& v) { fmt::print("{:<18} {}\n", k, v); };
    row("libtorch", s.torch_version);
    row("BLAS", s.blas.vendor + (s.blas.library.empty() ? "" : " (" + s.blas.library + ")"));
    if (!s.blas.details.empty()) row("BLAS config", s.blas.details);
    if (!s.blas.kernels.empty())
      row("BLAS kernels", s.blas.kernels + (s.blas.kernels_env.empty()
                                                ? " (OpenBLAS's choice for this CPU)"
                                                : " (OPENBLAS_CORETYPE=" + s.blas.kernels_env + " chose them)"));
    if (s.blas.threads) row("BLAS threads", std::to_string(s.blas.threads));
    row("torch threads", fmt::format("intra-op {}, inter-op {}", s.intra_op_threads, s.inter_op_threads));
    const auto peak = core::measure_matmul_peak();
    row("matmul", fmt::format("{:.1f} GFLOP/s ({}² float32, measured now; the benchmarks' yardstick)", peak.gflops,
                              peak.size));
    row("heap", core::allocator_settings().describe());
    row("HDF5", data::hdf5_version());
    row("CUDA", s.cuda_available ? fmt::format("available, {} device(s)", s.cuda_devices) : "not available (CPU only)");
#ifdef MVAM_WITH_SIM
    // Simulation: MuJoCo's library version and whether a headless GL context can be made.
    row("MuJoCo", sim::mujoco_version());
    const auto gl = sim::probe_gl();
    row("headless GL", gl.ok ? fmt::format("{}: {} ({})", gl.backend, gl.renderer, gl.version) : "unavailable");
    if (!gl.ok) {
      ++problems;
      fmt::print(stderr, "problem: {}\n", gl.error);
    }
#else
    row("simulator", "not built (-DMVAM_WITH_SIM=OFF): training, policy and server only");
#endif
    if (s.blas.is_reference()) {
      ++problems;
      fmt::print(stderr, "problem: libtorch is using the reference BLAS (~20x slower); fix: apt-get install "
                         "libopenblas0-pthread (scripts/setup.sh does)\n");
    } else if (s.blas.vendor == "unknown") {
      ++problems;
      fmt::print(stderr, "problem: no optimised BLAS found in the process; fix: apt-get install libopenblas0-pthread\n");
    }
    // The preset's published encoders: their files must be set and present.
    const auto cfg = opts->resolve();
    row("encoders", fmt::format("frame {}, text {} (preset {})", cfg.get_or<std::string>("frame_encoder.kind", ""),
                                cfg.get_or<std::string>("text_encoder.kind", ""), opts->preset));
    for (const auto& p : backbone::clip_setting_problems(cfg)) {
      ++problems;
      fmt::print(stderr, "problem: {}\n", p);
    }
    if (problems) throw Error(fmt::format("doctor found {} problem(s); see above", problems));
    fmt::print("all required parts present\n");
  });
}

}  // namespace mvam::cli
