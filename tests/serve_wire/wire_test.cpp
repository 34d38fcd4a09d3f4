// The serve wire codec: openpi msgpack_numpy frames from Python (golden), hand-made bytes for every error path,
// and replies an openpi client can unpack.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>

#include <msgpack.hpp>

#include "memoryvam/core/error.h"
#include "memoryvam/serve/client/policy_client.h"
#include "memoryvam/serve/wire/msgpack_numpy.h"
#include "memoryvam/serve/wire/observation_message.h"
#include "memoryvam/serve/wire/reply_message.h"
#include "support/temp_dir.h"

using namespace mvam;
using namespace mvam::serve::wire;

namespace {

const std::string kPrompt = "pick up the bowl and place it back on the plate";

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

uint8_t golden_pixel(int64_t h, int64_t w, int64_t c) { return static_cast<uint8_t>((7 * h + 3 * w + c) % 256); }

ObservationMessage valid_message() {
  ObservationMessage m;
  m.has_observation = true;
  m.image_height = m.image_width = 64;
  m.image.assign(64 * 64 * 3, 17);
  m.state = {0, 1, 2, 3, 4, 5, 6, 7};
  m.prompt = kPrompt;
  return m;
}

// Packs a map from hand-chosen entries: each entry writes its key and value with the raw packer.
using Packer = msgpack::packer<msgpack::sbuffer>;
struct Entry {
  std::string key;
  std::function<void(Packer&)> value;
};
std::string pack_map(const std::vector<Entry>& entries) {
  msgpack::sbuffer buf;
  Packer pk(buf);
  pk.pack_map(static_cast<uint32_t>(entries.size()));
  for (const auto& e : entries) {
    pk.pack(e.key);  // str keys, as a hand-written client sends them
    e.value(pk);
  }
  return std::string(buf.data(), buf.size());
}

Entry image_entry(const NdArray& a) { return {"observation/image", [a](Packer& pk) { pack_ndarray(pk, a); }}; }
Entry state_entry(std::vector<float> v) {
  return {"observation/state", [v](Packer& pk) { pack_ndarray(pk, NdArray::float32({static_cast<int64_t>(v.size())}, v)); }};
}
Entry prompt_entry() { return {"prompt", [](Packer& pk) { pk.pack(kPrompt); }}; }
NdArray image64() { return NdArray::uint8({64, 64, 3}, std::vector<uint8_t>(64 * 64 * 3, 9)); }

// Decodes and returns the error message ("" when it decoded).
std::string decode_error(const std::string& bytes, const WireLimits& limits = {}) {
  try {
    decode_observation(bytes.data(), bytes.size(), ObservationSpec{}, limits);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

#define EXPECT_ERROR_HAS(bytes, text)                                  \
  do {                                                                 \
    const std::string err_ = decode_error(bytes);                      \
    EXPECT_NE(err_.find(text), std::string::npos) << "error: " << err_; \
    EXPECT_EQ(err_.find('\n'), std::string::npos) << err_;             \
  } while (0)

}  // namespace

TEST(ServeWire, DecodesTheGoldenFramePackedByPythonMsgpackNumpy) {
  const std::string bytes = read_file(std::string(MVAM_TEST_DATA_DIR) + "/golden/serve/observation.msgpack");
  ASSERT_FALSE(bytes.empty()) << "run scripts/golden/serve_wire_golden.py";
  const ObservationMessage m = decode_observation(bytes.data(), bytes.size(), ObservationSpec{});
  EXPECT_TRUE(m.has_observation);
  EXPECT_FALSE(m.infer);
  EXPECT_FALSE(m.reset);  // a numpy bool scalar ({"__npgeneric__": ...})
  EXPECT_EQ(m.prompt, kPrompt);
  ASSERT_EQ(m.image.size(), 64u * 64 * 3);
  int64_t wrong = 0;
  for (int64_t h = 0; h < 64; ++h)
    for (int64_t w = 0; w < 64; ++w)
      for (int64_t c = 0; c < 3; ++c) wrong += m.image[(h * 64 + w) * 3 + c] != golden_pixel(h, w, c);
  EXPECT_EQ(wrong, 0);
  ASSERT_EQ(m.history.size(), 2u);
  for (int k = 0; k < 2; ++k)
    EXPECT_EQ(m.history[k][(5 * 64 + 9) * 3 + 1], static_cast<uint8_t>((golden_pixel(5, 9, 1) + 50 * (k + 1)) % 256));
  ASSERT_EQ(m.state.size(), 8u);  // float64 on the wire, float32 here
  for (int i = 0; i < 8; ++i) EXPECT_FLOAT_EQ(m.state[i], 0.5f - 0.125f * i);
}

TEST(ServeWire, OurEncoderIsByteIdenticalToPythonsForTheSameArrays) {
  // The project's msgpack_numpy writes the same bytes openpi's does; ours must too, key order aside: compare a
  // single-array frame with Python's packing of it.
  const mvam::test::TempDir dir;
  const std::string path = dir.file("py.msgpack");
  const std::string script = std::string("import sys; sys.path.insert(0, '") + MVAM_SOURCE_DIR +
                             "/scripts'); import numpy as np, msgpack_numpy; "
                             "open('" + path + "', 'wb').write(msgpack_numpy.packb({'a': np.arange(6, dtype=np.float32).reshape(2, 3)}))";
  ASSERT_EQ(std::system((std::string(MVAM_PYTHON) + " -c \"" + script + "\"").c_str()), 0);
  msgpack::sbuffer buf;
  Packer pk(buf);
  pk.pack_map(1);
  pk.pack(std::string("a"));
  pack_ndarray(pk, NdArray::float32({2, 3}, {0, 1, 2, 3, 4, 5}));
  EXPECT_EQ(std::string(buf.data(), buf.size()), read_file(path));
}

TEST(ServeWire, ObservationRoundTripsThroughTheClientEncoder) {
  ObservationMessage m = valid_message();
  m.infer = false;
  m.reset = true;
  m.history = {std::vector<uint8_t>(64 * 64 * 3, 1), std::vector<uint8_t>(64 * 64 * 3, 2)};
  const std::string bytes = encode_observation(m);
  const ObservationMessage d = decode_observation(bytes.data(), bytes.size(), ObservationSpec{});
  EXPECT_EQ(d.image, m.image);
  EXPECT_EQ(d.history, m.history);
  EXPECT_EQ(d.state, m.state);
  EXPECT_EQ(d.prompt, m.prompt);
  EXPECT_FALSE(d.infer);
  EXPECT_TRUE(d.reset);

  ObservationMessage reset_only;
  const std::string r = encode_observation(reset_only);
  reset_only.reset = true;
  const ObservationMessage dr = decode_observation(r.data(), r.size(), ObservationSpec{});
  EXPECT_TRUE(dr.reset);
  EXPECT_FALSE(dr.has_observation);
}

TEST(ServeWire, StrKeysFromHandWrittenClientsAreAccepted) {
  // pack_ndarray writes bin keys; here the array map itself uses str keys.
  const std::string bytes = pack_map({{"observation/image",
                                       [](Packer& pk) {
                                         pk.pack_map(4);
                                         pk.pack(std::string("__ndarray__")); pk.pack(true);
                                         pk.pack(std::string("data"));
                                         const std::vector<char> px(64 * 64 * 3, 3);
                                         pk.pack_bin(static_cast<uint32_t>(px.size()));
                                         pk.pack_bin_body(px.data(), static_cast<uint32_t>(px.size()));
                                         pk.pack(std::string("dtype")); pk.pack(std::string("|u1"));
                                         pk.pack(std::string("shape")); pk.pack(std::vector<int>{64, 64, 3});
                                       }},
                                      state_entry({0, 0, 0, 0, 0, 0, 0, 0}), prompt_entry(),
                                      {"observation/unknown_key", [](Packer& pk) { pk.pack(1); }}});
  const ObservationMessage m = decode_observation(bytes.data(), bytes.size(), ObservationSpec{});
  EXPECT_EQ(m.image[100], 3);
  EXPECT_TRUE(m.infer);
}

TEST(ServeWire, BadBytesAreOneLineErrorsNamingTheProblem) {
  EXPECT_ERROR_HAS(std::string("\xc1", 1), "not valid msgpack");           // 0xc1 is never used by msgpack
  EXPECT_ERROR_HAS(std::string("\x82\xa1", 2), "truncated");                 // a map that stops in a key
  EXPECT_ERROR_HAS(std::string(), "empty");
  EXPECT_ERROR_HAS(std::string("\x93\x01\x02\x03", 4), "expected a msgpack map");
  EXPECT_ERROR_HAS(std::string("\x80\x80", 2), "1 bytes after the msgpack map");
  // A map that claims 2^32 - 1 entries in five bytes must be refused by the limit, not allocated.
  EXPECT_ERROR_HAS(std::string("\xdf\xff\xff\xff\xff", 5), "not valid msgpack within the limits");
  // Deep nesting: 100 nested one-element arrays.
  EXPECT_ERROR_HAS(std::string(100, '\x91') + "\x01", "not valid msgpack within the limits");
  WireLimits small;
  small.max_message_bytes = 100;
  const std::string big = pack_map({image_entry(image64()), state_entry(std::vector<float>(8, 0)), prompt_entry()});
  EXPECT_NE(decode_error(big, small).find("more than the limit of 100"), std::string::npos) << decode_error(big, small);
}

TEST(ServeWire, WrongFieldsNameTheKeyAndTheFix) {
  const auto state = state_entry(std::vector<float>(8, 0));
  EXPECT_ERROR_HAS(pack_map({state, prompt_entry()}), "observation/image: missing");
  EXPECT_ERROR_HAS(pack_map({image_entry(NdArray::float32({64, 64, 3}, std::vector<float>(64 * 64 * 3, 0))), state, prompt_entry()}),
                   "observation/image: dtype \"<f4\" but images are uint8");
  EXPECT_ERROR_HAS(pack_map({image_entry(NdArray::uint8({32, 32, 3}, std::vector<uint8_t>(32 * 32 * 3))), state, prompt_entry()}),
                   "observation/image: shape [32, 32, 3] but this policy takes [64, 64, 3]");
  NdArray short_data = image64();
  short_data.data.resize(100);
  EXPECT_ERROR_HAS(pack_map({image_entry(short_data), state, prompt_entry()}), "observation/image: shape [64");
  NdArray big_endian = image64();
  big_endian.dtype = ">u2";
  EXPECT_ERROR_HAS(pack_map({image_entry(big_endian), state, prompt_entry()}), "big-endian");
  NdArray complex = image64();
  complex.dtype = "<c8";
  EXPECT_ERROR_HAS(pack_map({image_entry(complex), state, prompt_entry()}), "unsupported dtype \"<c8\"");
  EXPECT_ERROR_HAS(pack_map({{"observation/image", [](Packer& pk) { pk.pack(std::string("pixels")); }}, state, prompt_entry()}),
                   "observation/image: expected a numpy array");
  EXPECT_ERROR_HAS(pack_map({image_entry(image64()), prompt_entry()}), "observation/state: missing");
  EXPECT_ERROR_HAS(pack_map({image_entry(image64()), state_entry(std::vector<float>(7, 0)), prompt_entry()}),
                   "observation/state: shape [7] but this policy takes [8]");
  std::vector<float> nan_state(8, 0);
  nan_state[2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_ERROR_HAS(pack_map({image_entry(image64()), state_entry(nan_state), prompt_entry()}),
                   "observation/state: element 2 is not finite");
  EXPECT_ERROR_HAS(pack_map({image_entry(image64()), state}), "prompt: missing");
  EXPECT_ERROR_HAS(pack_map({image_entry(image64()), state, prompt_entry(), {"infer", [](Packer& pk) { pk.pack(std::string("yes")); }}}),
                   "infer: expected true or false");
  EXPECT_ERROR_HAS(pack_map({image_entry(image64()), state, prompt_entry(),
                             {"observation/history_image", [](Packer& pk) { pack_ndarray(pk, image64()); }}}),
                   "observation/history_image: shape [64, 64, 3] but this policy takes [n, 64, 64, 3]");
  WireLimits two;
  two.max_history_frames = 2;
  const std::string three = pack_map({image_entry(image64()), state, prompt_entry(),
                                      {"observation/history_image", [](Packer& pk) {
                                         pack_ndarray(pk, NdArray::uint8({3, 64, 64, 3}, std::vector<uint8_t>(3 * 64 * 64 * 3)));
                                       }}});
  EXPECT_NE(decode_error(three, two).find("3 frames, more than the limit of 2"), std::string::npos) << decode_error(three, two);
}

TEST(ServeWire, RepliesAndMetadataRoundTrip) {
  PolicyReply r;
  r.has_actions = true;
  r.horizon = 2;
  r.action_dim = 3;
  r.actions = {0.5f, -1, 2, 3, 4, -5.25f};
  r.completion = 0.75;
  r.done = true;
  r.stop_reason = "gate";
  r.step = 12;
  r.observed = 3;
  r.server_timing = {{"infer_ms", 1.5}, {"queue_ms", 0.25}};
  const std::string bytes = encode_reply(r);
  const PolicyReply d = decode_reply(bytes.data(), bytes.size());
  EXPECT_TRUE(d.has_actions);
  EXPECT_EQ(d.actions, r.actions);
  EXPECT_EQ(d.horizon, 2);
  EXPECT_EQ(d.action_dim, 3);
  EXPECT_DOUBLE_EQ(d.completion, 0.75);
  EXPECT_TRUE(d.done);
  EXPECT_EQ(d.stop_reason, "gate");
  EXPECT_EQ(d.step, 12);
  EXPECT_EQ(d.observed, 3);
  EXPECT_EQ(d.server_timing, r.server_timing);

  ServerMetadata m;
  m.action_horizon = 8;
  m.action_dim = 7;
  m.replan_every = 4;
  m.image_height = m.image_width = 64;
  m.state_size = 8;
  m.image_keys = {"observation/image"};
  m.instructions = {kPrompt};
  m.has_memory = true;
  m.variant = "full";
  m.backbone = "unet";
  const std::string mb = encode_metadata(m);
  const ServerMetadata dm = decode_metadata(mb.data(), mb.size());
  EXPECT_EQ(dm.action_horizon, 8);
  EXPECT_EQ(dm.instructions, m.instructions);
  EXPECT_EQ(dm.image_width, 64);
  EXPECT_TRUE(dm.needs_every_frame);
  EXPECT_EQ(dm.variant, "full");
}

TEST(ServeWire, RepliesUnpackAsNumpyArraysWithOpenpisUnpacker) {
  // openpi's unpackb finds arrays by *bytes* keys: a reply with str keys would reach its client as a dict.
  PolicyReply r;
  r.has_actions = true;
  r.horizon = 8;
  r.action_dim = 7;
  for (int i = 0; i < 56; ++i) r.actions.push_back(0.25f * i);
  r.server_timing = {{"infer_ms", 3.0}};
  const mvam::test::TempDir dir;
  const std::string path = dir.file("reply.msgpack");
  {
    std::ofstream out(path, std::ios::binary);
    const std::string bytes = encode_reply(r);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }
  const std::string script = std::string("import sys; sys.path.insert(0, '") + MVAM_SOURCE_DIR +
                             "/scripts'); import numpy as np, msgpack_numpy; r = msgpack_numpy.unpackb(open('" + path +
                             "', 'rb').read()); a = r['actions']; assert isinstance(a, np.ndarray) and a.dtype == "
                             "np.float32 and a.shape == (8, 7), (type(a), a); print(float(a.sum()))";
  FILE* p = popen((std::string(MVAM_PYTHON) + " -c \"" + script + "\" 2>&1").c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::array<char, 256> buf{};
  std::string out;
  while (size_t n = fread(buf.data(), 1, buf.size(), p)) out.append(buf.data(), n);
  EXPECT_EQ(pclose(p), 0) << out;
  EXPECT_NEAR(std::stod(out), 0.25 * 55 * 56 / 2, 1e-6) << out;
}

TEST(ServeWire, TheClientLibraryLinksWithoutLibtorchAndNamesAnAbsentServer) {
  // This program is built without libtorch: the client header and library must not need it.
  mvam::serve::PolicyClientOptions o;
  o.port = 1;  // nothing listens on port 1
  o.timeout_s = 5;
  try {
    mvam::serve::PolicyClient client(o);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot connect to the policy server at 127.0.0.1:1"), std::string::npos) << e.what();
  }
}
