// libFuzzer target: every decoder of outside bytes in the serve wire codec (observation frames on the server,
// replies and metadata on the client). A crash, a sanitizer report, a leak, or any exception other than
// mvam::Error is a finding. Built and run by scripts/fuzz_serve_wire.sh (clang-14, ASan + UBSan).
#include <cstddef>
#include <cstdint>

#include "memoryvam/core/error.h"
#include "memoryvam/serve/wire/observation_message.h"
#include "memoryvam/serve/wire/reply_message.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mvam::serve::wire;
  const char* bytes = reinterpret_cast<const char*>(data);
  // A small spec so that the fuzzer can reach the valid-image paths (8 × 8 × 3 = 192 bytes).
  ObservationSpec spec;
  spec.image_height = spec.image_width = 8;
  spec.state_dim = 3;
  WireLimits limits;
  limits.max_message_bytes = 1u << 20;
  limits.max_history_frames = 4;
  try {
    const ObservationMessage m = decode_observation(bytes, size, spec, limits);
    // What decoded re-encodes and decodes to the same fields.
    if (m.has_observation) {
      const std::string again = encode_observation(m);
      const ObservationMessage d = decode_observation(again.data(), again.size(), spec, limits);
      if (d.image != m.image || d.history != m.history || d.state != m.state || d.prompt != m.prompt) __builtin_trap();
    }
  } catch (const mvam::Error&) {
  }
  try {
    decode_reply(bytes, size);
  } catch (const mvam::Error&) {
  }
  try {
    decode_metadata(bytes, size);
  } catch (const mvam::Error&) {
  }
  return 0;
}
