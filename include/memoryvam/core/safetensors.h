#pragma once
// safetensors I/O: the standard format (8-byte little-endian header length N, N bytes of JSON header,
// then the raw little-endian tensor bytes), so files load with any safetensors reader.
//
//   mvam::core::TensorFile f;
//   f.tensors["w"] = torch::randn({3, 4});
//   mvam::core::write_safetensors("w.safetensors", f);   // written to a temporary name, then renamed
//   auto g = mvam::core::read_safetensors("w.safetensors");
//
// Supported dtypes: F64, F32, F16, BF16, I64, I32, I16, I8, U8, BOOL. Malformed input (short file, bad header
// length, bad JSON, unknown dtype, offsets past the end or overlapping, shape/byte-count mismatch) throws
// mvam::Error with a one-line message naming the file and the problem.
#include <map>
#include <string>

#include <ATen/core/Tensor.h>

namespace mvam::core {

/// Tensors by name plus the optional string-to-string "__metadata__" map. Keys are sorted (deterministic files).
struct TensorFile {
  std::map<std::string, at::Tensor> tensors;
  std::map<std::string, std::string> metadata;
};

/// Reads and validates a whole file. `path` is named in every error.
TensorFile read_safetensors(const std::string& path);

/// Parses an in-memory image of a file; `origin` names it in errors.
TensorFile parse_safetensors(const std::string& bytes, const std::string& origin);

/// Serialises to the in-memory image of a file (tensors are made contiguous and moved to the CPU).
std::string serialize_safetensors(const TensorFile& file);

/// Writes atomically: a temporary file in the same folder, then rename.
void write_safetensors(const std::string& path, const TensorFile& file);

/// The safetensors dtype string ("F32", ...) of a scalar type; throws for unsupported types.
std::string safetensors_dtype(at::ScalarType type);

}  // namespace mvam::core
