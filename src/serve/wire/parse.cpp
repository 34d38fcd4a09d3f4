#include "memoryvam/serve/wire/parse.h"

#include <string>

#include "memoryvam/core/error.h"

namespace mvam::serve::wire {

msgpack::object_handle parse_frame(const char* data, size_t size, const WireLimits& limits) {
  if (size > limits.max_message_bytes)
    throw Error("observation frame: " + std::to_string(size) + " bytes, more than the limit of " +
                std::to_string(limits.max_message_bytes) + " (metadata max_message_bytes)");
  if (size == 0) throw Error("observation frame: empty: send a msgpack map");
  // str/bin may be as long as the frame; containers and depth are what a tiny frame could blow up.
  const auto n = static_cast<uint32_t>(size);
  const msgpack::unpack_limit limit(limits.max_array_entries, limits.max_map_entries, n, n, n, limits.max_depth);
  size_t offset = 0;
  msgpack::object_handle handle;
  try {
    handle = msgpack::unpack(data, size, offset, nullptr, nullptr, limit);
  } catch (const msgpack::insufficient_bytes&) {
    throw Error("observation frame: truncated msgpack (" + std::to_string(size) + " bytes): send one complete msgpack map per frame");
  } catch (const std::exception& e) {
    throw Error(std::string("observation frame: not valid msgpack within the limits (") + e.what() +
                "): send one msgpack map per binary frame");
  }
  if (offset != size)
    throw Error("observation frame: " + std::to_string(size - offset) + " bytes after the msgpack map: send one map per frame");
  return handle;
}

}  // namespace mvam::serve::wire
