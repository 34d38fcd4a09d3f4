#pragma once
// One client frame of the policy server: an openpi-style observation map, decoded and validated without libtorch.
//
//   {"observation/image": ndarray [H, W, 3] |u1,            the camera frame of this step (agentview, upright)
//    "observation/state": ndarray [D_state] <f4 or <f8,     proprio (required when the policy has D_state > 0)
//    "observation/wrist_image": ndarray [h, w, 3] |u1,      accepted and checked, not used by this policy
//    "observation/history_image": ndarray [n, H, W, 3] |u1, frames since the last call, oldest first (optional)
//    "prompt": str,                                         the instruction
//    "infer": bool (default true),                          false = observe only: memory gets the frame, no plan
//    "reset": bool (default false)}                         start a new episode first ({"reset": true} alone: only that)
//
//   ObservationMessage m = decode_observation(bytes, size, spec, limits);   // throws mvam::Error, one line
//   std::string frame = encode_observation(m);                              // what a client sends
//
// Every error names the key and the fix, e.g. `observation/image: dtype "<f4" but images are uint8 ("|u1"):
// send np.uint8 pixels`. Unknown keys are ignored (openpi clients send extra ones).
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace mvam::serve::wire {

/// The observation keys (openpi's LIBERO names) and the memory extensions.
namespace keys {
inline constexpr const char* kImage = "observation/image";
inline constexpr const char* kWristImage = "observation/wrist_image";
inline constexpr const char* kState = "observation/state";
inline constexpr const char* kHistoryImage = "observation/history_image";
inline constexpr const char* kPrompt = "prompt";
inline constexpr const char* kInfer = "infer";
inline constexpr const char* kReset = "reset";
}  // namespace keys

/// Size limits on outside bytes, checked before anything is allocated for them.
struct WireLimits {
  /// Largest frame accepted (the WebSocket layer enforces it too).
  size_t max_message_bytes = 64u << 20;
  /// Most frames in one observation/history_image stack.
  int64_t max_history_frames = 256;
  /// Longest prompt in bytes.
  size_t max_prompt_bytes = 2048;
  /// Largest side of observation/wrist_image (the main image must match the policy exactly).
  int64_t max_image_side = 4096;
  /// Nesting depth, map entries and array entries msgpack may create while parsing.
  size_t max_depth = 8, max_map_entries = 256, max_array_entries = 1024;
};

/// What the served policy takes (the metadata's image size and state size).
struct ObservationSpec {
  int64_t image_height = 64, image_width = 64;
  /// D_state; 0 = the policy uses no proprio (observation/state is then optional and ignored).
  int64_t state_dim = 8;
};

/// A decoded, validated observation frame. Images are [H, W, 3] uint8 row-major, H × W = the spec's.
struct ObservationMessage {
  bool reset = false;
  bool infer = true;
  /// Whether the frame carries an observation (false for a bare {"reset": true}).
  bool has_observation = false;
  int64_t image_height = 0, image_width = 0;
  /// image [H, W, 3] of this step.
  std::vector<uint8_t> image;
  /// history [n][H·W·3]: earlier frames, oldest first, appended to the memory before `image`.
  std::vector<std::vector<uint8_t>> history;
  /// state [D_state] float32 (converted from float64), finite.
  std::vector<float> state;
  std::string prompt;
};

/// Parses and validates one frame. Throws mvam::Error with a one-line message naming the key and the fix.
ObservationMessage decode_observation(const char* data, size_t size, const ObservationSpec& spec,
                                      const WireLimits& limits = {});
/// The frame a client sends for `m` (openpi's msgpack_numpy encoding; `reset` / `infer` only when not default).
std::string encode_observation(const ObservationMessage& m);

}  // namespace mvam::serve::wire
