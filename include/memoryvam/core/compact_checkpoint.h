#pragma once
// A compact copy of a checkpoint for shipping (models/membench/): the weights and the metadata only — no optimizer
// state, no RNG — with floating-point weights stored as 16-bit floats. It is still a memoryvam checkpoint:
// core::load_checkpoint (and policy::Policy::load) read it, widening the 16-bit weights to the model's float32.
//
//   mvam::core::write_compact_checkpoint("runs/x/checkpoints/step_00004000.safetensors",
//                                        "models/membench/full.safetensors", at::kHalf);
#include <string>

#include <c10/core/ScalarType.h>

namespace mvam::core {

struct CompactSummary {
  int64_t tensors = 0;       ///< model tensors written
  int64_t bytes_in = 0;      ///< source file size
  int64_t bytes_out = 0;     ///< written file size
};

/// Writes the compact copy atomically. `dtype` is at::kHalf, at::kBFloat16 or at::kFloat. The source's metadata
/// is kept, with "compact_dtype" and "compact_source" (the source's file name) added. Throws mvam::Error when the
/// source is not a memoryvam checkpoint or `dtype` is not one of the three.
CompactSummary write_compact_checkpoint(const std::string& source, const std::string& out, c10::ScalarType dtype);

}  // namespace mvam::core
