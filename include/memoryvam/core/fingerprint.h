#pragma once
// Fingerprints of what a cache was computed from, so that a stale or foreign cache is recognised and rebuilt.
#include <string>

#include <torch/nn/module.h>

namespace mvam::core {

/// FNV-1a 64 over every parameter's and buffer's name, shape, dtype and bytes, as 16 hex digits: equal weights give
/// equal fingerprints, and changing any weight changes it (with overwhelming probability).
std::string module_fingerprint(const torch::nn::Module& module);

}  // namespace mvam::core
