#include "memoryvam/dist/world.h"

#include <cerrno>
#include <cstdlib>
#include <optional>

#include "memoryvam/core/error.h"

namespace mvam::dist {

namespace {

std::optional<std::string> env(const char* name) {
  const char* v = std::getenv(name);
  if (!v) return std::nullopt;
  return std::string(v);
}

/// An integer variable in [lo, hi], or an error that names it.
int env_int(const char* name, const std::string& text, long lo, long hi) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || errno != 0 || v < lo || v > hi)
    throw Error(std::string(name) + "=\"" + text + "\" is not an integer in [" + std::to_string(lo) + ", " +
                std::to_string(hi) + "]; unset it or give a valid value");
  return static_cast<int>(v);
}

}  // namespace

void World::validate() const {
  if (size < 1) throw Error("world size " + std::to_string(size) + " must be >= 1");
  if (rank < 0 || rank >= size)
    throw Error("rank " + std::to_string(rank) + " is outside a world of " + std::to_string(size));
  if (local_rank < 0 || local_rank >= size)
    throw Error("local rank " + std::to_string(local_rank) + " is outside a world of " + std::to_string(size));
  if (master_port <= 0 || master_port > 65535)
    throw Error("MASTER_PORT " + std::to_string(master_port) + " must be in [1, 65535]");
  if (master_addr.empty()) throw Error("MASTER_ADDR is empty; give rank 0's host");
}

World World::from_env() {
  World w;
  const auto rank = env("RANK"), size = env("WORLD_SIZE");
  if (!rank && !size) return w;
  if (!rank || !size)
    throw Error(std::string(rank ? "RANK" : "WORLD_SIZE") + " is set but " + (rank ? "WORLD_SIZE" : "RANK") +
                " is not; set both (torchrun does) or neither");
  w.size = env_int("WORLD_SIZE", *size, 1, 1 << 16);
  w.rank = env_int("RANK", *rank, 0, w.size - 1);
  if (const auto lr = env("LOCAL_RANK")) w.local_rank = env_int("LOCAL_RANK", *lr, 0, w.size - 1);
  if (const auto a = env("MASTER_ADDR")) w.master_addr = *a;
  if (const auto p = env("MASTER_PORT")) w.master_port = env_int("MASTER_PORT", *p, 1, 65535);
  else if (w.size > 1) throw Error("WORLD_SIZE=" + *size + " but MASTER_PORT is not set; give rank 0's store port");
  w.validate();
  return w;
}

}  // namespace mvam::dist
