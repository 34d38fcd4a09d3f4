#pragma once
// The server's replies: metadata on connect, then one reply per observation frame (msgpack, openpi's
// msgpack_numpy arrays), or an error as a text frame followed by close 1011.
//
//   metadata  {"policy": "memoryvam", "protocol": 1, "needs_every_frame": true, "action_horizon": H_a,
//              "action_dim": 7, "replan_every": n, "max_steps": t_max, "tau": τ, "image_size": [H, W],
//              "state_size": D_state, "image_keys": ["observation/image"], "instructions": [...],
//              "has_memory": bool, "variant": "full", "backbone": "unet", "max_history_frames": n_max,
//              "max_message_bytes": bytes}
//   infer     {"actions": ndarray [H_a, 7] <f4, "completion": q, "done": bool, "stop_reason": "running"|"gate"|
//              "max_steps", "step": t, "observed": frames appended, "server_timing": {"infer_ms": .., ...}}
//   observe   the same without "actions" and "completion" ("infer": false frames)
//   reset     {"reset": true, "step": 0, "done": false, "stop_reason": "running", "observed": 0, "server_timing": {}}
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace mvam::serve::wire {

/// What a client needs to know before its first step.
struct ServerMetadata {
  std::string policy = "memoryvam";
  int64_t protocol = 1;
  /// The policy must see every frame (memory and context): send "infer": false frames or history stacks between replans.
  bool needs_every_frame = true;
  int64_t action_horizon = 0, action_dim = 0, replan_every = 1, max_steps = 0;
  double tau = 0.5;
  int64_t image_height = 0, image_width = 0, state_size = 0;
  std::vector<std::string> image_keys;
  /// The trained instructions (empty = any instruction is accepted).
  std::vector<std::string> instructions;
  bool has_memory = false;
  std::string variant, backbone;
  int64_t max_history_frames = 0, max_message_bytes = 0;
};

/// One reply to an observation frame (or to a bare reset).
struct PolicyReply {
  /// Whether this reply carries an action chunk (an "infer" frame).
  bool has_actions = false;
  /// actions [horizon, action_dim] float32, robot units, row-major.
  std::vector<float> actions;
  int64_t horizon = 0, action_dim = 0;
  /// Cue Gate q of the latest plan (0 when the policy has no memory).
  double completion = 0.0;
  /// q ≥ τ at the latest plan, or max_steps frames seen.
  bool done = false;
  std::string stop_reason = "running";
  /// Frames seen since the episode began, and frames this message appended.
  int64_t step = 0, observed = 0;
  /// Whether the frame reset the episode.
  bool reset = false;
  /// Milliseconds: decode_ms, queue_ms, infer_ms (policy call), and the policy's stages.
  std::map<std::string, double> server_timing;
};

std::string encode_metadata(const ServerMetadata& m);
ServerMetadata decode_metadata(const char* data, size_t size);
std::string encode_reply(const PolicyReply& r);
/// Throws mvam::Error naming the field when the reply is malformed.
PolicyReply decode_reply(const char* data, size_t size);

}  // namespace mvam::serve::wire
