// The `memoryvam` command line, run as a user runs it: bad arguments give one line naming the problem, a non-zero
// exit and nothing written; machine-readable output parses.
#include <array>
#include <cstdio>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace {

namespace fs = std::filesystem;

struct CliRun {
  int exit_code = -1;
  std::string out;  // stdout and stderr together
};

CliRun run(const std::string& args) {
  const std::string cmd = std::string("cd ") + MVAM_SOURCE_DIR + " && " + MVAM_CLI + " " + args + " 2>&1";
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

}  // namespace
