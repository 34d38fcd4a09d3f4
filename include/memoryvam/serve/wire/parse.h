#pragma once
// Parsing one msgpack frame from outside bytes, bounded: size, nesting depth, map and array entries are limited
// before msgpack allocates for them, and trailing bytes after the first object are refused.
#include <cstddef>

#include <msgpack.hpp>

#include "memoryvam/serve/wire/observation_message.h"

namespace mvam::serve::wire {

/// Throws mvam::Error ("observation frame: ...") for bytes that are not exactly one msgpack object within limits.
msgpack::object_handle parse_frame(const char* data, size_t size, const WireLimits& limits);

}  // namespace mvam::serve::wire
