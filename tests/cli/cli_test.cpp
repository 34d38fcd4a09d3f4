// The `memoryvam` command line, run as a user runs it: bad arguments give one line naming the problem, a non-zero
// exit and nothing written; machine-readable output parses.
#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <iterator>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace {

namespace fs = std::filesystem;

struct CliRun {
  int exit_code = -1;
  std::string out;  // stdout and stderr together
};

// Runs `memoryvam args` from the source tree, with `env` ("NAME=value ...") set; with timeout_s > 0 it is killed
// after that long (exit code 124).
CliRun run(const std::string& args, int timeout_s = 0, const std::string& env = "") {
  const std::string limit = timeout_s > 0 ? "timeout " + std::to_string(timeout_s) + " " : "";
  const std::string cmd =
      std::string("cd ") + MVAM_SOURCE_DIR + " && " + env + (env.empty() ? "" : " ") + limit + MVAM_CLI + " " + args + " 2>&1";
  CliRun r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf{};
  while (size_t n = fread(buf.data(), 1, buf.size(), p)) r.out.append(buf.data(), n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string scratch(const std::string& name) {
  const auto p = fs::temp_directory_path() / ("mvam_cli_test_" + name);
  fs::remove_all(p);
  return p.string();
}

TEST(Cli, AnUnknownCommandIsNamedWithTheRealOnes) {
  const CliRun r = run("frobnicate");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.out.find("unknown command 'frobnicate'"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("eval"), std::string::npos) << r.out;
}

TEST(Cli, CollectOnAnUnknownTaskFailsWithoutWritingTheFile) {
  const std::string out = scratch("collect.hdf5");
  const CliRun r = run("collect --task no_such_task --episodes 1 --out " + out);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.out.find("unknown task 'no_such_task'"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(out));
}

TEST(Cli, EvalRefusesToOverrideATrainedSetting) {
  const std::string out = scratch("eval");
  const CliRun r = run("eval --checkpoint models/membench/full.safetensors --tasks bowl_plate --episodes 1 "
                       "--set stage2.lr=1 --out " + out);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.out.find("stage2.lr"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(out));
}

TEST(Cli, InferenceCommandsOnAMissingGpuFailByNameBeforeWriting) {
  // (This machine has no CUDA device; the GPU check runs these commands where one exists.)
  const std::string out = scratch("gpu"), data = scratch("gpu_data.hdf5");
  std::ofstream(data) << "not read: the device is checked first";
  const std::string gpu = " --set 'run.device=\"cuda\"'";
  for (const std::string args :
       {"eval --checkpoint models/membench/full.safetensors --tasks bowl_plate --episodes 1 --out " + out + gpu,
        "serve --checkpoint models/membench/full.safetensors --port 0" + gpu,
        "bench policy --preset tiny --calls 1" + gpu,
        "bench memory --preset tiny --repeats 1" + gpu,
        "embed --preset tiny --data " + data + " --out " + out + ".safetensors" + gpu,
        "eval-video --checkpoint " + data + " --data " + data + " --out " + out + " --device cuda"}) {
    const CliRun r = run(args, 120);
    EXPECT_EQ(r.exit_code, 1) << args << "\n" << r.out;
    EXPECT_NE(r.out.find("\"cuda\" but this libtorch sees no CUDA device"), std::string::npos)
        << args << "\n" << r.out;
    EXPECT_FALSE(fs::exists(out)) << args;
    EXPECT_FALSE(fs::exists(out + ".safetensors")) << args;
  }
  fs::remove(data);
}

TEST(Cli, TrainGateRefusesAMemorylessCheckpoint) {
  const std::string out = scratch("gate");
  const CliRun r = run("train gate --checkpoint models/membench/none.safetensors --tasks bowl_plate --out " + out);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.out.find("no Cue Gate"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(out));
}

TEST(Cli, BadNumbersAreRefusedBeforeAnythingRuns) {
  const std::string out = scratch("numbers");
  // Each would once have been accepted: a wrapped-around seed, an ignored budget, a NaN threshold.
  for (const std::string args : {"collect --task bowl_plate --episodes 1 --seed -1 --out " + out + ".hdf5",
                                 "collect --task bowl_plate --episodes 1 --speed-min 0 --out " + out + ".hdf5",
                                 "render --task bowl_plate --speed-min 1.5 --out " + out + ".hdf5",
                                 "train stage2 --data x.hdf5 --stage1 y --max-steps 0 --out " + out,
                                 "train stage2 --data x.hdf5 --stage1 y --minutes nan --out " + out,
                                 "eval-gate --checkpoint models/membench/full.safetensors --data x --thresholds nan --out " + out,
                                 "eval-gate --checkpoint models/membench/full.safetensors --data x --thresholds 1.5 --out " + out,
                                 "eval --checkpoint models/membench/full.safetensors --videos -1 --out " + out}) {
    const CliRun r = run(args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.out.find("must be"), std::string::npos) << args << "\n" << r.out;
    EXPECT_FALSE(fs::exists(out)) << args;
    EXPECT_FALSE(fs::exists(out + ".hdf5")) << args;
  }
}

TEST(Cli, InfoJsonParsesAndCountsTheTinyPreset) {
  const CliRun r = run("info --preset tiny --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(j.at("preset"), "tiny");
  EXPECT_GT(j.at("parameters").at("memory.recap").get<int64_t>(), 0);
}

TEST(Cli, InfoAndDoctorNameTheMissingClipFiles) {
  // The paper preset names CLIP for both encoders, with the weight paths left for the user to fill in.
  const CliRun info = run("info --preset paper");
  EXPECT_EQ(info.exit_code, 0) << info.out;
  EXPECT_NE(info.out.find("# missing: frame_encoder.weights is not set"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("# missing: text_encoder.merges is not set"), std::string::npos) << info.out;
  const CliRun doctor = run("doctor --preset paper");
  EXPECT_NE(doctor.exit_code, 0);
  EXPECT_NE(doctor.out.find("problem: frame_encoder.weights is not set"), std::string::npos) << doctor.out;
  const CliRun set = run("info --preset paper --set 'frame_encoder.weights=\"/nonexistent/ViT-B-32.safetensors\"'");
  EXPECT_NE(set.out.find("frame_encoder.weights = \"/nonexistent/ViT-B-32.safetensors\": no such file"),
            std::string::npos) << set.out;
}

// Without a working EGL (glvnd pointed at no vendor library) doctor names the missing piece and exits non-zero.
TEST(Cli, DoctorFailsWithoutHeadlessEgl) {
  const CliRun ok = run("doctor", 120);
  EXPECT_EQ(ok.exit_code, 0) << ok.out;
  const CliRun r = run("doctor", 120, "__EGL_VENDOR_LIBRARY_FILENAMES=/nonexistent.json");
  EXPECT_NE(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("headless GL        unavailable"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("problem:"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("fix: apt-get install libegl-mesa0"), std::string::npos) << r.out;
}

TEST(Cli, BenchEncoderPrintsEveryRowAsJson) {
  const CliRun r = run("bench encoder --batch 1 --repeats 1 --frame-size 32 --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  ASSERT_EQ(j["rows"].size(), 3u);
  EXPECT_EQ(j["rows"][0]["flops_per_frame"], 8817623040LL);
  EXPECT_NE(run("bench encoder --repeats 0").exit_code, 0);
}

TEST(Cli, SigintStopsCollectCleanlyWithExitCode130) {
  const std::string dir = scratch("sigint");
  fs::create_directories(dir);
  const std::string out = dir + "/bowl.hdf5";
  // A stale temporary of a killed earlier run (pid above any pid_max) is removed by the next collect.
  const std::string stale = out + ".tmp.999999999";
  std::FILE* f = std::fopen(stale.c_str(), "w");
  ASSERT_NE(f, nullptr);
  std::fclose(f);
  // Interrupt a 200-episode collection once it is under way (its temporary file exists: on a loaded machine a
  // fixed sleep could land before the handlers are installed); `wait` reports its exit status.
  const std::string cmd = std::string("cd ") + MVAM_SOURCE_DIR + " && (" + MVAM_CLI +
                          " collect --task bowl_plate --episodes 200 --out " + out + " > " + dir +
                          "/log.txt 2>&1 & pid=$!; for i in $(seq 1 1200); do [ -e " + out +
                          ".tmp.$pid ] && break; sleep 0.1; done; sleep 1; kill -INT $pid; wait $pid; echo rc=$?)";
  std::FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::array<char, 256> buf{};
  std::string text;
  while (size_t n = fread(buf.data(), 1, buf.size(), p)) text.append(buf.data(), n);
  pclose(p);
  EXPECT_NE(text.find("rc=130"), std::string::npos) << text;
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(stale));
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << "left behind: " << e.path();
  fs::remove_all(dir);
}

// `train ... --nproc 2`: the command runs itself as two Gloo ranks; rank 0 alone writes the run folder and prints, the
// checkpoint remembers the world size, and resuming it alone is refused with the way to resume it.
TEST(Cli, TrainWithNprocRunsTwoRanksAndRefusesAResumeOfAnotherSizeOrAMissingGpu) {
  const std::string dir = scratch("nproc");
  fs::create_directories(dir);
  const std::string data = dir + "/bowl.hdf5", out = dir + "/ae";
  ASSERT_EQ(run("collect --task bowl_plate --episodes 1 --out " + data).exit_code, 0);
  const CliRun two = run("train autoencoder --preset tiny --data " + data + " --nproc 2 --max-steps 3 --out " + out, 300);
  ASSERT_EQ(two.exit_code, 0) << two.out;
  EXPECT_NE(two.out.find("autoencoder: " + out + "/autoencoder.safetensors"), std::string::npos) << two.out;
  std::ifstream log(out + "/log.txt");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("data-parallel over 2 ranks"), std::string::npos) << text;
  std::ifstream metrics(out + "/metrics.jsonl");
  int lines = 0;
  for (std::string line; std::getline(metrics, line);) ++lines;
  EXPECT_EQ(lines, 1);  // the last step's line (log_every 20), from rank 0 only
  const CliRun alone = run("train autoencoder --preset tiny --data " + data + " --max-steps 5 --out " + out, 300);
  EXPECT_EQ(alone.exit_code, 1) << alone.out;
  EXPECT_NE(alone.out.find("resume with --nproc 2"), std::string::npos) << alone.out;
  // Asking for a GPU this machine does not have is one line naming the key, before anything is written.
  const CliRun gpu = run("train autoencoder --preset tiny --data " + data + " --set 'run.device=\"cuda\"' --out " + dir +
                         "/gpu", 300);
  EXPECT_EQ(gpu.exit_code, 1) << gpu.out;
  EXPECT_NE(gpu.out.find("run.device = \"cuda\""), std::string::npos) << gpu.out;
  EXPECT_FALSE(fs::exists(dir + "/gpu"));
  // A rank that fails on its input fails the launch with its exit code and its message.
  const CliRun bad = run("train autoencoder --preset tiny --data " + dir + "/missing.hdf5 --nproc 2 --out " + dir + "/bad", 300);
  EXPECT_EQ(bad.exit_code, 1) << bad.out;
  EXPECT_NE(bad.out.find("missing.hdf5"), std::string::npos) << bad.out;
  fs::remove_all(dir);
}

// The pipeline's backbones side by side ([reproduce] side_by_side): one lane process per backbone, whose lines carry
// its name; a lane that fails is named, the other's work is kept, and a rerun resumes.
TEST(Cli, ReproduceRunsItsPhasesInTwoLanesAndNamesAPhaseThatFails) {
  const std::string dir = scratch("lanes");
  const std::string plan = " --preset tiny --set 'reproduce.variants=[\"none\"]' --set reproduce.recon_ablation=false"
                           " --set reproduce.shuffled_control=false --set reproduce.heldout_demos=0";
  const CliRun r = run("reproduce" + plan + " --out " + dir + "/ok", 300);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const size_t one_done = r.out.find("[lane1] lane lane1 finished"), two_done = r.out.find("[lane2] lane lane2 finished");
  ASSERT_NE(one_done, std::string::npos) << r.out;
  ASSERT_NE(two_done, std::string::npos) << r.out;
  // At once, not one after the other: each lane printed before the other had finished.
  EXPECT_LT(r.out.find("[lane2] "), one_done) << r.out;
  EXPECT_LT(r.out.find("[lane1] "), two_done) << r.out;
  // A phase starts only after the phases it reads from are done, whichever lane ran them.
  for (const char* b : {"unet", "dit"}) {
    const std::string B(b);
    const size_t s1 = r.out.find("phase stage1/" + B + ": done"), s2 = r.out.find("phase stage2/" + B + "/none: starting");
    const size_t s2_done = r.out.find("phase stage2/" + B + "/none: done"), ev = r.out.find("phase eval/" + B + "/none: starting");
    ASSERT_NE(s1, std::string::npos) << B << r.out;
    ASSERT_NE(ev, std::string::npos) << B << r.out;
    EXPECT_LT(s1, s2) << B;
    EXPECT_LT(s2_done, ev) << B;
  }
  std::ifstream phases(dir + "/ok/report/phases.json");
  const auto j = nlohmann::json::parse(phases);
  std::map<std::string, int> by_lane;
  for (const auto& p : j) {
    const std::string name = p.at("name"), lane = p.value("lane", "");
    EXPECT_EQ(p.at("status"), "done") << name;
    const bool shared = name.rfind("collect/", 0) == 0 || name.rfind("embed/", 0) == 0 || name == "autoencoder" ||
                        name == "latents";
    if (shared) EXPECT_EQ(lane, "") << name;
    else EXPECT_TRUE(lane == "lane1" || lane == "lane2") << name << " ran in '" << lane << "'";
    if (!shared) ++by_lane[lane];
  }
  EXPECT_EQ(by_lane["lane1"] + by_lane["lane2"], 6);  // stage1, stage2, eval of each backbone
  EXPECT_GT(by_lane["lane1"], 0);
  EXPECT_GT(by_lane["lane2"], 0);
  for (const char* b : {"unet", "dit"})
    EXPECT_TRUE(fs::exists(dir + "/ok/eval/" + std::string(b) + "_none/bowl_plate.json")) << b;
  EXPECT_TRUE(fs::exists(dir + "/ok/report/report.md"));
  // The report names the command as given, its --set flags quoted as a shell needs them.
  std::ifstream meta_file(dir + "/ok/report/report_meta.json");
  EXPECT_EQ(nlohmann::json::parse(meta_file).at("command"),
            "memoryvam reproduce --preset tiny --set 'reproduce.variants=[\"none\"]' --set reproduce.recon_ablation=false"
            " --set reproduce.shuffled_control=false --set reproduce.heldout_demos=0 --out " + dir + "/ok");

  // A setting only the DiT reads fails the DiT's Stage 1; the UNet's phases still finish, the DiT's later phases do
  // not start, and no report is written.
  const CliRun bad = run("reproduce" + plan + " --set dit.feature_t=2 --out " + dir + "/bad", 300);
  EXPECT_EQ(bad.exit_code, 1) << bad.out;
  EXPECT_NE(bad.out.find("reproduce: phase stage1/dit failed"), std::string::npos) << bad.out;
  EXPECT_NE(bad.out.find("dit.feature_t"), std::string::npos) << bad.out;
  EXPECT_EQ(bad.out.find("phase stage2/dit/none: starting"), std::string::npos) << bad.out;
  EXPECT_TRUE(fs::exists(dir + "/bad/eval/unet_none/bowl_plate.json"));
  EXPECT_FALSE(fs::exists(dir + "/bad/report/report.md"));
  // Rerun with the setting fixed: the UNet's phases are skipped, the DiT's run.
  const CliRun again = run("reproduce" + plan + " --out " + dir + "/bad", 300);
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_EQ(again.out.find("phase stage1/unet: starting"), std::string::npos) << again.out;
  EXPECT_NE(again.out.find("phase stage1/dit: starting"), std::string::npos) << again.out;
  EXPECT_TRUE(fs::exists(dir + "/bad/report/report.md"));
  fs::remove_all(dir);
}

// The malformed-input corpus (scripts/make_bad_inputs.py) through every command that reads that kind of file:
// each run fails (non-zero), names the file, and writes nothing.
TEST(Cli, EveryMalformedInputIsRefusedByNameWithNothingWritten) {
  const std::string dir = scratch("bad_inputs");
  const CliRun made = [&] {
    CliRun r;
    const std::string cmd = std::string("cd ") + MVAM_SOURCE_DIR + " && " + MVAM_PYTHON +
                            " scripts/make_bad_inputs.py " + dir + " 2>&1";
    r.exit_code = std::system(cmd.c_str());
    return r;
  }();
  ASSERT_EQ(made.exit_code, 0);
  const std::string out = dir + "/out";
  // {kind, command with X = the bad file and O = the output}; export loads the checkpoint as a policy first, so it
  // refuses every bad checkpoint too.
  const std::vector<std::pair<std::string, std::string>> commands = {
      {"checkpoints", "eval --checkpoint X --tasks bowl_plate --episodes 1 --out O"},
      {"checkpoints", "train gate --checkpoint X --tasks bowl_plate --episodes 5 --out O"},
      {"datasets", "embed --data X --out O"},
      {"datasets", "eval-gate --checkpoint models/membench/full.safetensors --data X --out O"},
      {"configs", "info --preset X"},
      {"configs", "embed --preset X --data " + dir + "/valid.hdf5 --out O"},
  };
  int runs = 0;
  auto check = [&](const std::string& file, const std::string& command) {
    fs::remove_all(out);
    std::string args = command;
    args.replace(args.find('X'), 1, file);
    if (const auto o = args.find(" O"); o != std::string::npos) args.replace(o + 1, 1, out);
    const CliRun r = run(args, /*timeout_s=*/60);
    ++runs;
    EXPECT_NE(r.exit_code, 0) << args << "\n" << r.out;
    EXPECT_NE(r.exit_code, 124) << args << " hung";
    EXPECT_NE(r.out.find(fs::path(file).filename().string()), std::string::npos) << args << "\n" << r.out;
    EXPECT_FALSE(fs::exists(out)) << args << " wrote " << out;
  };
  for (const auto& [kind, command] : commands)
    for (const auto& e : fs::directory_iterator(dir + "/" + kind)) check(e.path().string(), command);
  for (const auto& e : fs::directory_iterator(dir + "/checkpoints")) check(e.path().string(), "export --checkpoint X --out O");
  std::printf("%d bad-input runs\n", runs);
  EXPECT_GE(runs, 62);
  fs::remove_all(dir);
}

}  // namespace
