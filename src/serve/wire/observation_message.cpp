#include "memoryvam/serve/wire/observation_message.h"

#include <cmath>

#include "memoryvam/serve/wire/msgpack_numpy.h"
#include "memoryvam/serve/wire/parse.h"

namespace mvam::serve::wire {

namespace {

std::string image_shape(const ObservationSpec& s) {
  return shape_string({s.image_height, s.image_width, 3});
}

// An image field must be uint8 [H, W, 3] of exactly the policy's size (the server does not resize: a resize the
// training data never saw would change what the policy computes).
NdArray read_image(const msgpack::object& o, const std::string& key, const std::vector<int64_t>& want,
                   const std::string& fix) {
  NdArray a = read_ndarray(o, key);
  if (a.dtype != "|u1" && a.dtype != "=u1")
    throw Error(key + ": dtype \"" + a.dtype + "\" but images are uint8 (\"|u1\"): send np.uint8 pixels in [0, 255]");
  if (a.shape != want) throw Error(key + ": shape " + shape_string(a.shape) + " but this policy takes " + shape_string(want) + fix);
  return a;
}

std::vector<float> read_state(const msgpack::object& o, int64_t dim) {
  const std::string key = keys::kState;
  NdArray a = read_ndarray(o, key);
  if (a.shape != std::vector<int64_t>{dim})
    throw Error(key + ": shape " + shape_string(a.shape) + " but this policy takes [" + std::to_string(dim) +
                "] (metadata state_size): send [ee_pos(3), ee_ori(3), gripper(2)] as one flat array");
  std::vector<float> out(static_cast<size_t>(dim));
  if (a.dtype == "<f4" || a.dtype == "=f4") {
    std::memcpy(out.data(), a.data.data(), out.size() * sizeof(float));
  } else if (a.dtype == "<f8" || a.dtype == "=f8") {
    for (size_t i = 0; i < out.size(); ++i) {
      double v;
      std::memcpy(&v, a.data.data() + i * sizeof(double), sizeof(double));
      out[i] = static_cast<float>(v);
    }
  } else {
    throw Error(key + ": dtype \"" + a.dtype + "\" but state is float (\"<f4\" or \"<f8\"): send np.float32");
  }
  for (size_t i = 0; i < out.size(); ++i)
    if (!std::isfinite(out[i]))
      throw Error(key + ": element " + std::to_string(i) + " is not finite (NaN or Inf, or beyond float32): send finite values");
  return out;
}

}  // namespace

ObservationMessage decode_observation(const char* data, size_t size, const ObservationSpec& spec,
                                      const WireLimits& limits) {
  const msgpack::object_handle handle = parse_frame(data, size, limits);
  const msgpack::object& root = handle.get();
  if (root.type != msgpack::type::MAP)
    throw Error("observation frame: expected a msgpack map of observation keys (e.g. {\"observation/image\": ..., "
                "\"prompt\": ...}), got another msgpack type");
  ObservationMessage m;
  m.image_height = spec.image_height;
  m.image_width = spec.image_width;
  if (const auto* v = map_find(root, keys::kReset)) m.reset = read_bool(*v, keys::kReset);
  if (const auto* v = map_find(root, keys::kInfer)) m.infer = read_bool(*v, keys::kInfer);

  const auto* image = map_find(root, keys::kImage);
  const auto* history = map_find(root, keys::kHistoryImage);
  // A bare {"reset": true} starts an episode and carries nothing else.
  if (m.reset && !image && !history) return m;
  if (!image)
    throw Error(std::string(keys::kImage) + ": missing: every frame needs the camera image " + image_shape(spec) +
                " uint8 (or send {\"reset\": true} alone to start an episode)");
  m.has_observation = true;
  const std::string size_fix = " (metadata image_size): resize on the client to the trained resolution";
  m.image = read_image(*image, keys::kImage, {spec.image_height, spec.image_width, 3}, size_fix).data;

  if (history) {
    NdArray h = read_ndarray(*history, keys::kHistoryImage);
    if (h.shape.size() != 4 || h.shape[1] != spec.image_height || h.shape[2] != spec.image_width || h.shape[3] != 3)
      throw Error(std::string(keys::kHistoryImage) + ": shape " + shape_string(h.shape) + " but this policy takes [n, " +
                  std::to_string(spec.image_height) + ", " + std::to_string(spec.image_width) +
                  ", 3]: stack the frames since the last call, oldest first");
    if (h.dtype != "|u1" && h.dtype != "=u1")
      throw Error(std::string(keys::kHistoryImage) + ": dtype \"" + h.dtype + "\" but images are uint8 (\"|u1\")");
    if (h.shape[0] > limits.max_history_frames)
      throw Error(std::string(keys::kHistoryImage) + ": " + std::to_string(h.shape[0]) + " frames, more than the limit of " +
                  std::to_string(limits.max_history_frames) + " (metadata max_history_frames): call more often or "
                  "send \"infer\": false frames in between");
    const size_t frame = static_cast<size_t>(spec.image_height * spec.image_width * 3);
    for (int64_t i = 0; i < h.shape[0]; ++i)
      m.history.emplace_back(h.data.begin() + static_cast<std::ptrdiff_t>(i * frame),
                             h.data.begin() + static_cast<std::ptrdiff_t>((i + 1) * frame));
  }

  if (const auto* w = map_find(root, keys::kWristImage)) {
    NdArray a = read_ndarray(*w, keys::kWristImage);
    if (a.dtype != "|u1" && a.dtype != "=u1")
      throw Error(std::string(keys::kWristImage) + ": dtype \"" + a.dtype + "\" but images are uint8 (\"|u1\")");
    if (a.shape.size() != 3 || a.shape[2] != 3 || a.shape[0] > limits.max_image_side || a.shape[1] > limits.max_image_side)
      throw Error(std::string(keys::kWristImage) + ": shape " + shape_string(a.shape) + " but images are [h, w, 3] with sides ≤ " +
                  std::to_string(limits.max_image_side));
  }

  const auto* state = map_find(root, keys::kState);
  if (spec.state_dim > 0) {
    if (!state)
      throw Error(std::string(keys::kState) + ": missing: this policy takes proprio [" + std::to_string(spec.state_dim) +
                  "] float (metadata state_size)");
    m.state = read_state(*state, spec.state_dim);
  }

  const auto* prompt = map_find(root, keys::kPrompt);
  if (!prompt || !read_text(*prompt, m.prompt))
    throw Error(std::string(keys::kPrompt) + ": missing or not a string: send the task instruction (metadata instructions)");
  if (m.prompt.size() > limits.max_prompt_bytes)
    throw Error(std::string(keys::kPrompt) + ": " + std::to_string(m.prompt.size()) + " bytes, more than the limit of " +
                std::to_string(limits.max_prompt_bytes));
  return m;
}

std::string encode_observation(const ObservationMessage& m) {
  msgpack::sbuffer buf;
  msgpack::packer<msgpack::sbuffer> pk(buf);
  if (!m.has_observation) {
    pk.pack_map(1);
    pk.pack(std::string(keys::kReset));
    pk.pack(true);
    return std::string(buf.data(), buf.size());
  }
  const int64_t H = m.image_height, W = m.image_width;
  const uint32_t entries = 2 + (m.state.empty() ? 0 : 1) + (m.history.empty() ? 0 : 1) + (m.infer ? 0 : 1) + (m.reset ? 1 : 0);
  pk.pack_map(entries);
  pk.pack(std::string(keys::kImage));
  pack_ndarray(pk, NdArray::uint8({H, W, 3}, m.image));
  if (!m.state.empty()) {
    pk.pack(std::string(keys::kState));
    pack_ndarray(pk, NdArray::float32({static_cast<int64_t>(m.state.size())}, m.state));
  }
  if (!m.history.empty()) {
    std::vector<uint8_t> stacked;
    for (const auto& f : m.history) stacked.insert(stacked.end(), f.begin(), f.end());
    pk.pack(std::string(keys::kHistoryImage));
    pack_ndarray(pk, NdArray::uint8({static_cast<int64_t>(m.history.size()), H, W, 3}, std::move(stacked)));
  }
  pk.pack(std::string(keys::kPrompt));
  pk.pack(m.prompt);
  if (!m.infer) {
    pk.pack(std::string(keys::kInfer));
    pk.pack(false);
  }
  if (m.reset) {
    pk.pack(std::string(keys::kReset));
    pk.pack(true);
  }
  return std::string(buf.data(), buf.size());
}

}  // namespace mvam::serve::wire
