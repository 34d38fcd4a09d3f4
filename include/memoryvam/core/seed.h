#pragma once
// Seeding: one base seed per run, derived seeds per purpose so that, e.g., evaluation episodes never share
// initial states with training episodes.
#include <cstdint>
#include <string_view>

namespace mvam::core {

/// Seeds libtorch's default CPU generator (and CUDA's, when present).
void seed_everything(uint64_t seed);

/// A stable 64-bit seed derived from a base seed and a tag (splitmix64 over FNV-1a of the tag).
uint64_t derive_seed(uint64_t base, std::string_view tag);

}  // namespace mvam::core
