#include "memoryvam/serve/wire/reply_message.h"

#include <cstring>

#include "memoryvam/serve/wire/msgpack_numpy.h"
#include "memoryvam/serve/wire/parse.h"

namespace mvam::serve::wire {

namespace {

using Packer = msgpack::packer<msgpack::sbuffer>;

void key(Packer& pk, const char* k) { pk.pack(std::string(k)); }

// Replies and metadata come from our own server; the limits only keep a confused client from a wild parse.
msgpack::object_handle parse_reply(const char* data, size_t size, const char* what) {
  WireLimits limits;
  limits.max_message_bytes = 1u << 30;
  try {
    return parse_frame(data, size, limits);
  } catch (const Error& e) {
    throw Error(std::string(what) + ": " + e.what());
  }
}

const msgpack::object& need(const msgpack::object& root, const char* k, const char* what) {
  const msgpack::object* v = map_find(root, k);
  if (!v) throw Error(std::string(what) + ": missing \"" + k + "\"");
  return *v;
}

int64_t read_int(const msgpack::object& o, const std::string& k) { return static_cast<int64_t>(read_number(o, k)); }

std::vector<std::string> read_strings(const msgpack::object& o, const std::string& k) {
  if (o.type != msgpack::type::ARRAY) throw Error(k + ": expected a list of strings");
  std::vector<std::string> out(o.via.array.size);
  for (uint32_t i = 0; i < o.via.array.size; ++i)
    if (!read_text(o.via.array.ptr[i], out[i])) throw Error(k + ": expected a list of strings");
  return out;
}

std::string read_string(const msgpack::object& o, const std::string& k) {
  std::string s;
  if (!read_text(o, s)) throw Error(k + ": expected a string");
  return s;
}

}  // namespace

std::string encode_metadata(const ServerMetadata& m) {
  msgpack::sbuffer buf;
  Packer pk(buf);
  pk.pack_map(18);
  key(pk, "policy"); pk.pack(m.policy);
  key(pk, "protocol"); pk.pack(m.protocol);
  key(pk, "needs_every_frame"); pk.pack(m.needs_every_frame);
  key(pk, "action_horizon"); pk.pack(m.action_horizon);
  key(pk, "action_dim"); pk.pack(m.action_dim);
  key(pk, "replan_every"); pk.pack(m.replan_every);
  key(pk, "max_steps"); pk.pack(m.max_steps);
  key(pk, "tau"); pk.pack(m.tau);
  key(pk, "image_size"); pk.pack_array(2); pk.pack(m.image_height); pk.pack(m.image_width);
  key(pk, "state_size"); pk.pack(m.state_size);
  key(pk, "image_keys"); pk.pack(m.image_keys);
  key(pk, "instructions"); pk.pack(m.instructions);
  key(pk, "has_memory"); pk.pack(m.has_memory);
  key(pk, "variant"); pk.pack(m.variant);
  key(pk, "backbone"); pk.pack(m.backbone);
  key(pk, "max_history_frames"); pk.pack(m.max_history_frames);
  key(pk, "max_message_bytes"); pk.pack(m.max_message_bytes);
  key(pk, "reply_keys"); pk.pack(std::vector<std::string>{"actions", "completion", "done", "stop_reason", "step",
                                                          "observed", "server_timing"});
  return std::string(buf.data(), buf.size());
}

ServerMetadata decode_metadata(const char* data, size_t size) {
  const char* what = "server metadata";
  const auto handle = parse_reply(data, size, what);
  const msgpack::object& r = handle.get();
  if (r.type != msgpack::type::MAP) throw Error("server metadata: expected a msgpack map");
  ServerMetadata m;
  m.policy = read_string(need(r, "policy", what), "policy");
  m.protocol = read_int(need(r, "protocol", what), "protocol");
  m.needs_every_frame = read_bool(need(r, "needs_every_frame", what), "needs_every_frame");
  m.action_horizon = read_int(need(r, "action_horizon", what), "action_horizon");
  m.action_dim = read_int(need(r, "action_dim", what), "action_dim");
  m.replan_every = read_int(need(r, "replan_every", what), "replan_every");
  m.max_steps = read_int(need(r, "max_steps", what), "max_steps");
  m.tau = read_number(need(r, "tau", what), "tau");
  const msgpack::object& size_obj = need(r, "image_size", what);
  if (size_obj.type != msgpack::type::ARRAY || size_obj.via.array.size != 2)
    throw Error("server metadata: image_size must be [H, W]");
  m.image_height = read_int(size_obj.via.array.ptr[0], "image_size");
  m.image_width = read_int(size_obj.via.array.ptr[1], "image_size");
  m.state_size = read_int(need(r, "state_size", what), "state_size");
  m.image_keys = read_strings(need(r, "image_keys", what), "image_keys");
  m.instructions = read_strings(need(r, "instructions", what), "instructions");
  m.has_memory = read_bool(need(r, "has_memory", what), "has_memory");
  m.variant = read_string(need(r, "variant", what), "variant");
  m.backbone = read_string(need(r, "backbone", what), "backbone");
  m.max_history_frames = read_int(need(r, "max_history_frames", what), "max_history_frames");
  m.max_message_bytes = read_int(need(r, "max_message_bytes", what), "max_message_bytes");
  return m;
}

std::string encode_reply(const PolicyReply& r) {
  msgpack::sbuffer buf;
  Packer pk(buf);
  pk.pack_map(6 + (r.has_actions ? 2 : 0) + (r.reset ? 1 : 0));
  if (r.has_actions) {
    key(pk, "actions");
    pack_ndarray(pk, NdArray::float32({r.horizon, r.action_dim}, r.actions));
    key(pk, "completion"); pk.pack(r.completion);
  }
  if (r.reset) { key(pk, "reset"); pk.pack(true); }
  key(pk, "done"); pk.pack(r.done);
  key(pk, "stop_reason"); pk.pack(r.stop_reason);
  key(pk, "step"); pk.pack(r.step);
  key(pk, "observed"); pk.pack(r.observed);
  key(pk, "server_timing"); pk.pack(r.server_timing);
  // openpi clients index the reply by the keys they know; this one says which message it answers.
  key(pk, "kind"); pk.pack(std::string(r.has_actions ? "actions" : r.observed > 0 ? "observed" : "reset"));
  return std::string(buf.data(), buf.size());
}

PolicyReply decode_reply(const char* data, size_t size) {
  const char* what = "policy reply";
  const auto handle = parse_reply(data, size, what);
  const msgpack::object& o = handle.get();
  if (o.type != msgpack::type::MAP) throw Error("policy reply: expected a msgpack map");
  PolicyReply r;
  if (const auto* a = map_find(o, "actions")) {
    const NdArray arr = read_ndarray(*a, "actions");
    if (arr.dtype != "<f4" || arr.shape.size() != 2)
      throw Error("policy reply: actions must be [H_a, action_dim] float32, got " + arr.dtype + " " + shape_string(arr.shape));
    r.has_actions = true;
    r.horizon = arr.shape[0];
    r.action_dim = arr.shape[1];
    r.actions.resize(static_cast<size_t>(arr.numel()));
    std::memcpy(r.actions.data(), arr.data.data(), arr.data.size());
    r.completion = read_number(need(o, "completion", what), "completion");
  }
  if (const auto* v = map_find(o, "reset")) r.reset = read_bool(*v, "reset");
  r.done = read_bool(need(o, "done", what), "done");
  r.stop_reason = read_string(need(o, "stop_reason", what), "stop_reason");
  r.step = read_int(need(o, "step", what), "step");
  r.observed = read_int(need(o, "observed", what), "observed");
  const msgpack::object& t = need(o, "server_timing", what);
  if (t.type != msgpack::type::MAP) throw Error("policy reply: server_timing must be a map");
  for (uint32_t i = 0; i < t.via.map.size; ++i) {
    std::string k;
    if (!read_text(t.via.map.ptr[i].key, k)) throw Error("policy reply: server_timing keys must be strings");
    r.server_timing[k] = read_number(t.via.map.ptr[i].val, "server_timing." + k);
  }
  return r;
}

}  // namespace mvam::serve::wire
