#include "memoryvam/core/safetensors.h"

#include <sys/stat.h>

#include <cstdlib>
#include <cstring>
#include <fstream>

#include <torch/torch.h>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace {

using mvam::core::TensorFile;

const std::vector<std::pair<std::string, at::ScalarType>> kAll = {
    {"F64", at::kDouble}, {"F32", at::kFloat}, {"F16", at::kHalf}, {"BF16", at::kBFloat16}, {"I64", at::kLong},
    {"I32", at::kInt},    {"I16", at::kShort}, {"I8", at::kChar},  {"U8", at::kByte},       {"BOOL", at::kBool}};

// The values scripts/safetensors_interop.py writes and expects (see its docstring).
at::Tensor expected(const std::string& dtype, at::ScalarType type) {
  at::Tensor i = torch::arange(6, torch::kDouble);
  at::Tensor v;
  if (dtype == "F64" || dtype == "F32" || dtype == "F16" || dtype == "BF16") v = (i - 2.5) * 0.5;
  else if (dtype == "U8") v = torch::remainder(37 * i, 256);
  else if (dtype == "BOOL") v = torch::remainder(i, 2) == 0;
  else v = 3 * i - 7;
  return v.reshape({2, 3}).to(type);
}

TensorFile all_dtypes() {
  TensorFile f;
  for (const auto& [name, type] : kAll) f.tensors["t_" + name] = expected(name, type);
  f.metadata["writer"] = "memoryvam";
  return f;
}

std::string python() { return MVAM_PYTHON; }

// Builds a file image from a header string and a data section.
std::string image(const std::string& header, const std::string& data, int64_t len_override = -1) {
  uint64_t n = len_override >= 0 ? static_cast<uint64_t>(len_override) : header.size();
  std::string out(reinterpret_cast<const char*>(&n), 8);
  return out + header + data;
}

void expect_rejected(const std::string& bytes, const std::string& needle) {
  try {
    mvam::core::parse_safetensors(bytes, "bad.safetensors");
    FAIL() << "accepted a malformed file (expected: " << needle << ")";
  } catch (const mvam::Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("bad.safetensors"), std::string::npos) << msg;
    EXPECT_NE(msg.find(needle), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << "error must be one line: " << msg;
  }
}

TEST(Safetensors, RoundTripsEveryDtype) {
  mvam::test::TempDir dir;
  const TensorFile f = all_dtypes();
  mvam::core::write_safetensors(dir.file("a.safetensors"), f);
  const TensorFile g = mvam::core::read_safetensors(dir.file("a.safetensors"));
  ASSERT_EQ(g.tensors.size(), kAll.size());
  EXPECT_EQ(g.metadata.at("writer"), "memoryvam");
  for (const auto& [name, type] : kAll) {
    const at::Tensor& t = g.tensors.at("t_" + name);
    EXPECT_EQ(t.scalar_type(), type) << name;
    EXPECT_TRUE(torch::equal(t, f.tensors.at("t_" + name))) << name;
  }
}

TEST(Safetensors, HeaderIsAlignedAndDataIsRaw) {
  TensorFile f;
  f.tensors["x"] = torch::tensor({1.0f, -2.0f});
  const std::string bytes = mvam::core::serialize_safetensors(f);
  uint64_t n;
  std::memcpy(&n, bytes.data(), 8);
  EXPECT_EQ(n % 8, 0u);
  ASSERT_EQ(bytes.size(), 8 + n + 8);
  float v[2];
  std::memcpy(v, bytes.data() + 8 + n, 8);
  EXPECT_EQ(v[0], 1.0f);
  EXPECT_EQ(v[1], -2.0f);
}

TEST(Safetensors, PythonReadsOurFiles) {
  mvam::test::TempDir dir;
  mvam::core::write_safetensors(dir.file("cpp.safetensors"), all_dtypes());
  const std::string cmd = python() + " scripts/safetensors_interop.py check " + dir.file("cpp.safetensors");
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
}

TEST(Safetensors, WeReadPythonFiles) {
  mvam::test::TempDir dir;
  const std::string cmd = python() + " scripts/safetensors_interop.py write " + dir.file("py.safetensors");
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const TensorFile g = mvam::core::read_safetensors(dir.file("py.safetensors"));
  EXPECT_EQ(g.metadata.at("writer"), "python");
  for (const auto& [name, type] : kAll) {
    const at::Tensor& t = g.tensors.at("t_" + name);
    EXPECT_EQ(t.scalar_type(), type) << name;
    EXPECT_TRUE(torch::equal(t, expected(name, type))) << name << ": " << t;
  }
}

TEST(Safetensors, RejectsTruncatedFiles) {
  const std::string good = mvam::core::serialize_safetensors(all_dtypes());
  expect_rejected(good.substr(0, 5), "shorter than the 8-byte header length");
  expect_rejected(good.substr(0, 40), "header length");
  expect_rejected(good.substr(0, good.size() - 3), "outside");
}

TEST(Safetensors, RejectsMalformedHeaders) {
  const std::string data(8, '\0');
  expect_rejected(image("{", data), "not valid JSON");
  expect_rejected(image("[1, 2]", data), "not a JSON object");
  expect_rejected(image(R"({"x": {"dtype": "F32", "shape": [2]}})", data), "data_offsets");
  expect_rejected(image(R"({"x": {"dtype": "Q7", "shape": [2], "data_offsets": [0, 8]}})", data), "unsupported dtype 'Q7'");
  expect_rejected(image(R"({"x": {"dtype": "F32", "shape": [3], "data_offsets": [0, 8]}})", data), "needs 12 bytes");
  expect_rejected(image(R"({"x": {"dtype": "F32", "shape": [-2], "data_offsets": [0, 8]}})", data), "negative");
  expect_rejected(image(R"({"x": {"dtype": "F32", "shape": [2], "data_offsets": [0, 16]}})", data), "outside");
  expect_rejected(image(R"({"x": {"dtype": "F32", "shape": [2], "data_offsets": [8, 0]}})", data), "outside");
  expect_rejected(image(R"({"x": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]},
                            "y": {"dtype": "F32", "shape": [1], "data_offsets": [2, 6]}})", data), "overlap");
  expect_rejected(image(R"({"x": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}})", data), "trailing");
  expect_rejected(image(R"({"__metadata__": {"a": 1}})", ""), "not a string");
  expect_rejected(image("{}", "", 1ll << 40), "header length");
}

TEST(Safetensors, MissingFileNamesThePath) {
  try {
    mvam::core::read_safetensors("/nonexistent/w.safetensors");
    FAIL();
  } catch (const mvam::Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/w.safetensors"), std::string::npos);
  }
}

TEST(Safetensors, NonRegularFilesAreRefusedWithoutReading) {
  // A device, a FIFO nobody writes to, and a folder: each read forever, blocked, or failed obscurely before.
  mvam::test::TempDir dir;
  const std::string fifo = dir.file("w.safetensors");
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  for (const std::string& path : {std::string("/dev/zero"), fifo, dir.path()}) {
    try {
      mvam::core::read_safetensors(path);
      ADD_FAILURE() << path << " was read";
    } catch (const mvam::Error& e) {
      EXPECT_NE(std::string(e.what()).find(path + ": not a regular file"), std::string::npos) << e.what();
    }
  }
}

TEST(Safetensors, FailedWriteLeavesNoFile) {
  mvam::test::TempDir dir;
  TensorFile f;
  f.tensors["x"] = torch::zeros({2}, torch::kComplexFloat);  // unsupported: must throw before anything is written
  EXPECT_THROW(mvam::core::write_safetensors(dir.file("x.safetensors"), f), mvam::Error);
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

}  // namespace
