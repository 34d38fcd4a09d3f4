#include "memoryvam/core/compact_checkpoint.h"

#include <filesystem>

#include <torch/torch.h>

#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"

namespace mvam::core {

CompactSummary write_compact_checkpoint(const std::string& source, const std::string& out, c10::ScalarType dtype) {
  if (dtype != at::kHalf && dtype != at::kBFloat16 && dtype != at::kFloat)
    throw Error("compact checkpoint: dtype must be f16, bf16 or f32");
  read_checkpoint_info(source);  // throws for anything but a memoryvam checkpoint
  TensorFile in = read_safetensors(source);
  TensorFile f;
  f.metadata = in.metadata;
  f.metadata["compact_dtype"] = c10::toString(dtype);
  f.metadata["compact_source"] = std::filesystem::path(source).filename().string();
  CompactSummary s;
  // Weights only ("model/..."); floating ones narrowed, integer buffers kept as they are.
  for (const auto& [k, v] : in.tensors) {
    if (k.rfind("model/", 0) != 0) continue;
    f.tensors[k] = at::isFloatingType(v.scalar_type()) ? v.to(dtype).contiguous() : v;
    ++s.tensors;
  }
  write_safetensors(out, f);
  s.bytes_in = static_cast<int64_t>(std::filesystem::file_size(source));
  s.bytes_out = static_cast<int64_t>(std::filesystem::file_size(out));
  return s;
}

}  // namespace mvam::core
