// HDF5 datasets: exact round trip, LIBERO files written by h5py, h5py reading memoryvam files, damaged files.
#include <gtest/gtest.h>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <functional>
#include <fstream>
#include <random>
#include <thread>

#include "memoryvam/core/error.h"
#include "memoryvam/data/episode.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "support/fixture.h"

namespace mvam::data {
namespace {

namespace fs = std::filesystem;

// Runs a command, returning its stdout; sets *rc to its exit status.
std::string run_capture(const std::string& cmd, int* rc) {
  std::string out;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) {
    *rc = -1;
    return out;
  }
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int status = ::pclose(p);
  *rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

// A random episode built through EpisodeBuilder, as `collect` does.
Episode random_episode(const std::string& task, int64_t T, int64_t H, int64_t W, uint64_t seed) {
  at::manual_seed(static_cast<int64_t>(seed));
  EpisodeBuilder b(task, "put the " + task + " back", seed, H, W, /*joint_dim=*/2);
  const at::Tensor agent = at::randint(0, 256, {T, H, W, 3}).to(at::kByte);
  const at::Tensor eye = at::randint(0, 256, {T, H, W, 3}).to(at::kByte);
  const at::Tensor low = at::randn({T, 20});
  for (int64_t t = 0; t < T; ++t) {
    const float* l = low[t].data_ptr<float>();
    StepRecord s;
    s.agentview_rgb = agent[t].data_ptr<uint8_t>();
    s.eye_in_hand_rgb = eye[t].data_ptr<uint8_t>();
    s.ee_pos = {l[0], l[1], l[2]};
    s.ee_ori = {l[3], l[4], l[5]};
    s.gripper_states = {l[6], l[7]};
    s.joint_states = {l[8], l[9]};
    s.action = {l[10], l[11], l[12], l[13], l[14], l[15], t % 2 ? 1.0F : -1.0F};
    s.reward = l[16];
    s.done = false;
    s.subgoal_progress = static_cast<int32_t>(t / 3);
    b.add_step(s);
  }
  return b.finish(seed % 2 == 0);
}

TEST(EpisodeBuilder, CopiesStepsAndMarksLastDone) {
  Episode ep = random_episode("bowl_x3", 5, 4, 6, 3);
  ep.validate();
  EXPECT_EQ(ep.length(), 5);
  EXPECT_EQ(ep.agentview_rgb.sizes(), (std::vector<int64_t>{5, 4, 6, 3}));
  EXPECT_EQ(ep.dones.sum().item<int64_t>(), 1);
  EXPECT_EQ(ep.dones[4].item<int64_t>(), 1);
  EXPECT_EQ(ep.subgoal_progress[4].item<int32_t>(), 1);
  EXPECT_FLOAT_EQ(ep.actions[1][6].item<float>(), 1.0F);
  EXPECT_FALSE(ep.success);
}

TEST(EpisodeBuilder, RejectsWrongSizes) {
  EpisodeBuilder b("t", "i", 0, 2, 2, 3);
  std::vector<uint8_t> img(12, 0);
  StepRecord s;
  s.agentview_rgb = img.data();
  s.eye_in_hand_rgb = img.data();
  s.ee_pos = {0, 0, 0};
  s.ee_ori = {0, 0, 0};
  s.gripper_states = {0, 0};
  s.joint_states = {0, 0};  // joint_dim is 3
  s.action = std::vector<float>(7, 0.0F);
  try {
    b.add_step(s);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("joint_states"), std::string::npos) << e.what();
  }
  EXPECT_EQ(b.length(), 0);
  s.joint_states = {1, 2, 3};
  s.eye_in_hand_rgb = nullptr;
  EXPECT_THROW(b.add_step(s), Error);
}

TEST(Hdf5Dataset, WriteThenReadIsIdentical) {
  test::TempDir dir;
  const std::string path = dir.file("set.hdf5");
  std::vector<Episode> eps = {random_episode("bowl_x3", 7, 8, 10, 1), random_episode("bowl_x3", 3, 8, 10, 2),
                              random_episode("swap2", 12, 8, 10, 3)};
  write_dataset(path, eps);
  EXPECT_FALSE(fs::exists(path + ".tmp." + std::to_string(::getpid())));
  DatasetReader r(path);
  ASSERT_EQ(r.size(), 3);
  EXPECT_EQ(r.info().demos, (std::vector<std::string>{"demo_0", "demo_1", "demo_2"}));
  EXPECT_EQ(r.info().default_task, "bowl_x3");
  EXPECT_EQ(r.info().default_instruction, "put the bowl_x3 back");
  for (int64_t i = 0; i < 3; ++i) {
    const Episode back = r.read(i);
    EXPECT_TRUE(episodes_equal(back, eps[static_cast<size_t>(i)])) << "demo " << i;
    EXPECT_EQ(back.seed, eps[static_cast<size_t>(i)].seed);
    EXPECT_EQ(back.success, eps[static_cast<size_t>(i)].success);
    EXPECT_EQ(back.task, eps[static_cast<size_t>(i)].task);
  }
  // A low-dimensional-only read leaves the images out and keeps the rest.
  const Episode low = r.read("demo_2", ReadOptions{false});
  EXPECT_FALSE(low.agentview_rgb.defined());
  EXPECT_TRUE(at::equal(low.actions, eps[2].actions));
  // Uncompressed writing gives the same content.
  DatasetWriterOptions raw;
  raw.image_compression = 0;
  write_dataset(dir.file("raw.hdf5"), eps, raw);
  EXPECT_TRUE(episodes_equal(read_dataset(dir.file("raw.hdf5"))[2], eps[2]));
}

TEST(Hdf5Dataset, UnclosedWriterLeavesNothing) {
  test::TempDir dir;
  const std::string path = dir.file("never.hdf5");
  {
    DatasetWriter w(path);
    w.write(random_episode("t", 2, 2, 2, 5));
    EXPECT_TRUE(fs::exists(path + ".tmp." + std::to_string(::getpid())));
    EXPECT_FALSE(fs::exists(path));
  }
  EXPECT_FALSE(fs::exists(path));
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(Hdf5Dataset, ReadsLiberoLayoutWrittenByH5py) {
  test::TempDir dir;
  const std::string path = dir.file("libero.hdf5");
  int rc = 0;
  const std::string out = run_capture(std::string(MVAM_PYTHON) + " scripts/make_libero_fixture.py " + path, &rc);
  ASSERT_EQ(rc, 0) << out;
  DatasetReader r(path);
  // Numeric demo order, the instruction from problem_info, the task from the bddl file name.
  ASSERT_EQ(r.info().demos, (std::vector<std::string>{"demo_0", "demo_1", "demo_10"}));
  const int64_t lengths[] = {3, 4, 5};
  const int64_t ids[] = {0, 1, 10};
  for (int64_t i = 0; i < 3; ++i) {
    const Episode ep = r.read(i);
    const int64_t T = lengths[i], d = ids[i];
    ASSERT_EQ(ep.length(), T);
    EXPECT_EQ(ep.task, "bowl_to_plate");
    EXPECT_EQ(ep.instruction, "pick up the black bowl and place it back on the plate");
    EXPECT_TRUE(ep.success);
    EXPECT_EQ(ep.seed, 0U);
    ep.validate();
    // Closed-form values from the script's docstring, recomputed here.
    for (int64_t t = 0; t < T; ++t) {
      for (int64_t j = 0; j < 7; ++j)
        EXPECT_FLOAT_EQ(ep.actions[t][j].item<float>(), static_cast<float>(0.01 * t + 0.1 * j - 0.3 + 1000.0 * d));
      EXPECT_FLOAT_EQ(ep.ee_pos[t][2].item<float>(), static_cast<float>(t + 1.0));
      EXPECT_FLOAT_EQ(ep.ee_ori[t][1].item<float>(), static_cast<float>(-t - 0.25));
      EXPECT_FLOAT_EQ(ep.gripper_states[t][1].item<float>(), 0.08F);
      EXPECT_FLOAT_EQ(ep.joint_states[t][6].item<float>(), static_cast<float>(0.6 + t));
      EXPECT_EQ(ep.dones[t].item<int64_t>(), t == T - 1 ? 1 : 0);
      EXPECT_FLOAT_EQ(ep.rewards[t].item<float>(), t == T - 1 ? 1.0F : 0.0F);
      EXPECT_EQ(ep.subgoal_progress[t].item<int32_t>(), 0);
    }
    EXPECT_EQ(ep.joint_states.size(1), 7);
    EXPECT_EQ(ep.agentview_rgb.sizes(), (std::vector<int64_t>{T, 6, 8, 3}));
    const int64_t t = T - 1, y = 5, x = 7, c = 2;
    EXPECT_EQ(ep.agentview_rgb[t][y][x][c].item<int64_t>(), (7 * t + 3 * y + 5 * x + c + d) % 256);
    EXPECT_EQ(ep.eye_in_hand_rgb[t][y][x][c].item<int64_t>(), ((255 - (7 * t + 3 * y + 5 * x + c + d)) % 256 + 256) % 256);
  }
}

TEST(Hdf5Dataset, EmptyDatasetsAndEmptyDemosAreRefusedByName) {
  test::TempDir dir;
  const std::string empty = dir.file("empty.hdf5"), zero = dir.file("zero.hdf5");
  int rc = 0;
  const std::string py = std::string(MVAM_PYTHON) + " -c \"import h5py, numpy, sys; f = h5py.File(sys.argv[1], 'w'); "
                         "g = f.create_group('data'); ";
  run_capture(py + "\" " + empty, &rc);
  ASSERT_EQ(rc, 0);
  run_capture(py + "d = g.create_group('demo_0'); d.attrs['instruction'] = 'x'; "
                   "d['actions'] = numpy.zeros((0, 7), 'f4')\" " + zero, &rc);
  ASSERT_EQ(rc, 0);
  auto message = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string m1 = message([&] { DatasetReader r(empty); });
  EXPECT_NE(m1.find(empty), std::string::npos) << m1;
  EXPECT_NE(m1.find("no demonstrations"), std::string::npos) << m1;
  const std::string m2 = message([&] { DatasetReader(zero).read(0); });
  EXPECT_NE(m2.find("data/demo_0 has no steps"), std::string::npos) << m2;
}

TEST(Hdf5Dataset, MissingKeyNamesFileAndKey) {
  test::TempDir dir;
  const std::string path = dir.file("drop.hdf5");
  int rc = 0;
  const std::string out =
      run_capture(std::string(MVAM_PYTHON) + " scripts/make_libero_fixture.py " + path + " --drop obs/ee_pos", &rc);
  ASSERT_EQ(rc, 0) << out;
  DatasetReader r(path);
  EXPECT_NO_THROW(r.read(0));
  try {
    r.read(1);
    FAIL() << "expected a missing-key error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path), std::string::npos) << msg;
    EXPECT_NE(msg.find("missing key data/demo_1/obs/ee_pos"), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
  // No instruction anywhere is also a missing key.
  const std::string bare = dir.file("bare.hdf5");
  run_capture(std::string(MVAM_PYTHON) + " scripts/make_libero_fixture.py " + bare + " --no-problem-info", &rc);
  ASSERT_EQ(rc, 0);
  try {
    DatasetReader(bare).read(0);
    FAIL() << "expected a missing-instruction error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("instruction"), std::string::npos) << e.what();
  }
}

TEST(Hdf5Dataset, H5pyReadsMemoryvamFilesWithLiberoKeys) {
  test::TempDir dir;
  const std::string path = dir.file("mine.hdf5");
  std::vector<Episode> eps = {random_episode("bowl_x3", 6, 16, 16, 11), random_episode("bowl_x3", 9, 16, 16, 12)};
  write_dataset(path, eps);
  int rc = 0;
  const std::string out = run_capture(
      std::string(MVAM_PYTHON) + " scripts/check_dataset.py " + path + " --demos 2 --resolution 16", &rc);
  ASSERT_EQ(rc, 0) << out;
  // Compare the sums h5py saw with the tensors written.
  const auto j = nlohmann::json::parse(out.substr(out.find('{')));
  ASSERT_EQ(j["num_demos"].get<int>(), 2);
  for (size_t i = 0; i < 2; ++i) {
    const auto& d = j["demos"][i];
    EXPECT_EQ(d["T"].get<int64_t>(), eps[i].length());
    EXPECT_EQ(d["seed"].get<uint64_t>(), eps[i].seed);
    EXPECT_EQ(d["task"].get<std::string>(), "bowl_x3");
    EXPECT_NEAR(d["action_sum"].get<double>(), eps[i].actions.to(at::kDouble).sum().item<double>(), 1e-9);
    EXPECT_EQ(d["agentview_sum"].get<int64_t>(), eps[i].agentview_rgb.to(at::kLong).sum().item<int64_t>());
    EXPECT_EQ(d["progress_last"].get<int64_t>(), eps[i].subgoal_progress[-1].item<int32_t>());
  }
  // The checker itself fails on a file that lacks the keys (it can fail).
  const std::string libero = dir.file("libero.hdf5");
  run_capture(std::string(MVAM_PYTHON) + " scripts/make_libero_fixture.py " + libero, &rc);
  const std::string bad = run_capture(std::string(MVAM_PYTHON) + " scripts/check_dataset.py " + libero, &rc);
  EXPECT_EQ(rc, 1) << bad;
  EXPECT_NE(bad.find("subgoal_progress"), std::string::npos) << bad;
}

// Writes the LIBERO fixture, edits it with the h5py statements `edit` (the file is `f`), reads demo `demo` and
// returns the reader's error ("" when the read succeeded).
std::string read_error_after_edit(const test::TempDir& dir, const std::string& edit, int64_t demo) {
  const std::string path = dir.file("libero.hdf5");
  int rc = 0;
  std::string out = run_capture(std::string(MVAM_PYTHON) + " scripts/make_libero_fixture.py " + path, &rc);
  EXPECT_EQ(rc, 0) << out;
  out = run_capture(std::string(MVAM_PYTHON) + " -c \"import h5py, sys; f = h5py.File(sys.argv[1], 'r+'); " + edit +
                        "\" " + path,
                    &rc);
  EXPECT_EQ(rc, 0) << out;
  try {
    DatasetReader(path).read(demo);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Hdf5Dataset, FloatImagesAreRefusedNotCast) {
  // The same frames as float32 in [0, 1], as some exporters write them.
  test::TempDir dir;
  const std::string err = read_error_after_edit(
      dir,
      "g = f['data/demo_0/obs']; x = g['agentview_rgb'][()] / 255.0; del g['agentview_rgb']; "
      "g.create_dataset('agentview_rgb', data=x.astype('float32'))",
      0);
  EXPECT_NE(err.find("agentview_rgb is stored as float; images must be uint8"), std::string::npos) << err;
}

TEST(Hdf5Dataset, AnImplausibleDeclaredShapeIsRefusedBeforeAllocating) {
  // Found by scripts/fuzz_readers.sh: an extent read from the file reached the allocator, whose c10 error did not
  // name the file. Here: actions declared [2^40, 7] (HDF5 stores no data for unwritten chunks).
  test::TempDir dir;
  const std::string err = read_error_after_edit(
      dir,
      "g = f['data/demo_0']; del g['actions']; "
      "g.create_dataset('actions', shape=(2**40, 7), dtype='f4', chunks=(1, 7))",
      0);
  EXPECT_NE(err.find("data/demo_0/actions declares an implausible shape"), std::string::npos) << err;
}

TEST(Hdf5Dataset, NaNInARecordedSignalNamesFileFieldAndStep) {
  test::TempDir dir;
  const std::string err = read_error_after_edit(dir, "f['data/demo_1/obs/ee_pos'][2, 1] = float('nan')", 1);
  EXPECT_NE(err.find("data/demo_1/obs/ee_pos holds NaN or infinite values (first at step 2)"), std::string::npos)
      << err;
}

TEST(Hdf5Dataset, NonRegularFilesAreRefusedWithoutReading) {
  test::TempDir dir;
  const std::string fifo = dir.file("fifo.hdf5");
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  for (const std::string& path : {std::string("/dev/zero"), fifo, dir.path()}) {
    try {
      read_dataset(path);
      ADD_FAILURE() << path << " was read";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(path + ": not a regular file"), std::string::npos) << e.what();
    }
  }
}

TEST(Hdf5Dataset, TruncatedOrGarbageFileIsAClearError) {
  test::TempDir dir;
  const std::string path = dir.file("full.hdf5");
  write_dataset(path, {random_episode("bowl_x3", 10, 32, 32, 4), random_episode("bowl_x3", 10, 32, 32, 5)});
  std::ifstream in(path, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_GT(bytes.size(), 10000U);
  // Cut the file at several points; every one is rejected with one line that names the file.
  for (double frac : {0.02, 0.3, 0.6, 0.95, 0.999}) {
    const std::string cut = dir.file("cut.hdf5");
    std::ofstream(cut, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size() * frac));
    try {
      read_dataset(cut);
      FAIL() << "truncated at " << frac << " was accepted";
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(cut), std::string::npos) << msg;
      EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    }
  }
  // On another thread too (HDF5's error-stack setting is per thread) the error is ours alone: nothing on stderr.
  const std::string cut = dir.file("cut.hdf5");
  std::ofstream(cut, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size() * 0.6));
  bool threw = false;
  ::testing::internal::CaptureStderr();
  std::thread([&] {
    try {
      read_dataset(cut);
    } catch (const Error&) {
      threw = true;
    }
  }).join();
  const std::string printed = ::testing::internal::GetCapturedStderr();
  EXPECT_TRUE(threw);
  EXPECT_EQ(printed, "");
  // Not HDF5 at all, and no file.
  std::ofstream(dir.file("junk.hdf5")) << "this is not an hdf5 file";
  EXPECT_THROW(DatasetReader(dir.file("junk.hdf5")), Error);
  EXPECT_THROW(DatasetReader(dir.file("absent.hdf5")), Error);
}

TEST(Hdf5Dataset, CorruptedBytesAreDetectedNotSilentlyRead) {
  // Checksums on data chunks and on the chunk index (HDF5 1.10 format): damaged bytes anywhere give an error, or
  // (when they hit unused space) the original content, never different values and never a crash.
  test::TempDir dir;
  const std::string path = dir.file("ok.hdf5");
  const std::vector<Episode> eps = {random_episode("bowl_x3", 12, 16, 16, 21), random_episode("bowl_x3", 9, 16, 16, 22)};
  write_dataset(path, eps);
  std::ifstream in(path, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::mt19937 rng(7);
  int errors = 0, same = 0;
  const int trials = 60;
  for (int trial = 0; trial < trials; ++trial) {
    std::string b = bytes;
    const size_t at = rng() % b.size(), n = 1 + rng() % 32;
    for (size_t i = at; i < std::min(b.size(), at + n); ++i) b[i] = static_cast<char>(b[i] ^ (1 + rng() % 255));
    const std::string bad = dir.file("bad.hdf5");
    std::ofstream(bad, std::ios::binary).write(b.data(), static_cast<std::streamsize>(b.size()));
    try {
      const auto back = read_dataset(bad);
      ASSERT_EQ(back.size(), eps.size()) << "bytes " << at << "+" << n;
      for (size_t i = 0; i < eps.size(); ++i) ASSERT_TRUE(episodes_equal(back[i], eps[i])) << "bytes " << at << "+" << n;
      ++same;
    } catch (const Error& e) {
      ++errors;
    }
  }
  std::printf("corruptions: %d errors, %d read back unchanged\n", errors, same);
  EXPECT_GE(errors, trials * 8 / 10);
}

TEST(Hdf5Dataset, ReportsLibraryVersion) {
  const std::string v = hdf5_version();
  EXPECT_EQ(v.rfind("1.", 0), 0U) << v;
}

}  // namespace
}  // namespace mvam::data
