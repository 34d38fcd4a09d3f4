// Small core utilities: shape checks, progress lines, seeds, atomic files, metrics, system info.
#include <csignal>
#include <fstream>

#include <unistd.h>

#include <torch/torch.h>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"
#include "memoryvam/core/metrics.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/core/system_info.h"
#include "memoryvam/core/temp_path.h"
#include "support/fixture.h"

namespace {

TEST(Shape, MismatchNamesTensorAndShapes) {
  const at::Tensor x = torch::zeros({2, 3, 4});
  EXPECT_NO_THROW(mvam::check_shape(x, {2, -1, 4}, "history"));
  try {
    mvam::check_shape(x, {2, 5, 4}, "history");
    FAIL();
  } catch (const mvam::Error& e) {
    EXPECT_STREQ(e.what(), "history: expected shape [2, 5, 4], got [2, 3, 4]");
  }
  EXPECT_THROW(mvam::check_shape(x, {2, 3}, "h"), mvam::Error);
  EXPECT_THROW(mvam::check_finite(torch::tensor({1.0f, NAN}), "obs"), mvam::Error);
  EXPECT_NO_THROW(mvam::check_finite(torch::tensor({1.0f, 2.0f}), "obs"));
}

TEST(Progress, LineShowsCountRateAndEta) {
  mvam::core::Progress p("collect", 10, "ep");
  p.update(5, "ok 5/5");
  const std::string s = p.line();
  EXPECT_NE(s.find("collect"), std::string::npos);
  EXPECT_NE(s.find("5/10"), std::string::npos);
  EXPECT_NE(s.find("ep/s"), std::string::npos);
  EXPECT_NE(s.find("ETA"), std::string::npos);
  EXPECT_NE(s.find("ok 5/5"), std::string::npos);
  EXPECT_EQ(mvam::core::format_duration(3725), "1h02m");
  EXPECT_EQ(mvam::core::format_duration(185), "3m05s");
  EXPECT_EQ(mvam::core::format_duration(12), "12s");
}

TEST(Seed, DerivedSeedsAreStableAndDistinct) {
  EXPECT_EQ(mvam::core::derive_seed(1, "eval"), mvam::core::derive_seed(1, "eval"));
  EXPECT_NE(mvam::core::derive_seed(1, "eval"), mvam::core::derive_seed(1, "train"));
  EXPECT_NE(mvam::core::derive_seed(1, "eval"), mvam::core::derive_seed(2, "eval"));
  mvam::core::seed_everything(5);
  const at::Tensor a = torch::randn({4});
  mvam::core::seed_everything(5);
  EXPECT_TRUE(torch::equal(a, torch::randn({4})));
}

TEST(AtomicFile, UncommittedWriteLeavesNothing) {
  mvam::test::TempDir dir;
  {
    mvam::core::AtomicFile f(dir.file("out.txt"));
    f.stream() << "partial";
  }
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
  mvam::core::write_file_atomic(dir.file("out.txt"), "done");
  EXPECT_EQ(mvam::core::read_file(dir.file("out.txt")), "done");
  EXPECT_THROW(mvam::core::AtomicFile(dir.file("missing/out.txt")), mvam::Error);
}

TEST(AtomicFile, StaleTemporariesOfDeadProcessesAreRemoved) {
  mvam::test::TempDir dir;
  // 999999999 is above any pid_max, so no such process runs; the parent of this test runs.
  const std::string dead = dir.file("step_00000100.safetensors.tmp.999999999");
  const std::string alive = dir.file("other.hdf5.tmp." + std::to_string(::getppid()));
  std::ofstream(dead) << "half";
  std::ofstream(alive) << "in use";
  mvam::core::write_file_atomic(dir.file("out.txt"), "done");
  EXPECT_FALSE(std::filesystem::exists(dead));
  EXPECT_TRUE(std::filesystem::exists(alive));
  EXPECT_EQ(mvam::core::temp_path("x"), "x.tmp." + std::to_string(::getpid()));
}

TEST(Interrupt, ProgressStopsTheLoopWithTheSignalsExitCode) {
  mvam::core::Progress p("train", 10, "step");
  p.update(1);
  mvam::core::request_stop_for_test(SIGTERM);
  try {
    p.update(1);
    ADD_FAILURE() << "no stop";
  } catch (const mvam::core::Interrupted& e) {
    EXPECT_EQ(e.exit_code(), 143);
    EXPECT_STREQ(e.what(), "interrupted by SIGTERM");
  }
  mvam::core::request_stop_for_test(0);
  EXPECT_NO_THROW(p.update(1));
  EXPECT_EQ(p.count(), 2);
}

TEST(Metrics, AppendsOneJsonObjectPerLine) {
  mvam::test::TempDir dir;
  {
    mvam::core::MetricsWriter m(dir.file("metrics.jsonl"));
    m.log(1, {{"loss", 0.5}});
  }
  mvam::core::MetricsWriter m(dir.file("metrics.jsonl"));
  m.log(2, {{"loss", 0.25}});
  std::ifstream in(dir.file("metrics.jsonl"));
  std::string l1, l2;
  std::getline(in, l1);
  std::getline(in, l2);
  EXPECT_EQ(l1, R"({"step":1,"loss":0.5})");
  EXPECT_EQ(l2, R"({"step":2,"loss":0.25})");
}

TEST(SystemInfo, FindsAnOptimisedBlas) {
  // Force libtorch to load its BLAS before asking.
  (void)torch::mm(torch::ones({8, 8}), torch::ones({8, 8}));
  const auto s = mvam::core::system_info();
  EXPECT_FALSE(s.torch_version.empty());
  EXPECT_EQ(s.blas.vendor, "OpenBLAS") << "loaded: " << s.blas.library << " (run scripts/setup.sh)";
  EXPECT_GT(s.intra_op_threads, 0);
  // Its kernel family, and whether the environment chose it.
  EXPECT_FALSE(s.blas.kernels.empty());
  const char* forced = std::getenv("OPENBLAS_CORETYPE");
  EXPECT_EQ(s.blas.kernels_env, forced ? forced : "");
}

TEST(SystemInfo, SetsTheBlasThreadCount) {
  (void)torch::mm(torch::ones({8, 8}), torch::ones({8, 8}));
  const int before = mvam::core::system_info().blas.threads;
  ASSERT_TRUE(mvam::core::set_blas_threads(1));
  EXPECT_EQ(mvam::core::system_info().blas.threads, 1);
  ASSERT_TRUE(mvam::core::set_blas_threads(before));
  EXPECT_EQ(mvam::core::system_info().blas.threads, before);
}

}  // namespace
