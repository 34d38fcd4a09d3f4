#include "memoryvam/core/safetensors.h"

#include <cstring>
#include <limits>
#include <vector>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"

namespace mvam::core {

namespace {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "safetensors I/O assumes a little-endian host");

// Headers above this size are rejected as corrupt rather than allocated (the reference reader uses 100 MB).
constexpr uint64_t kMaxHeaderBytes = 100ull << 20;

struct DtypeInfo {
  const char* name;
  at::ScalarType type;
};
constexpr DtypeInfo kDtypes[] = {
    {"F64", at::kDouble}, {"F32", at::kFloat}, {"F16", at::kHalf}, {"BF16", at::kBFloat16},
    {"I64", at::kLong},   {"I32", at::kInt},   {"I16", at::kShort}, {"I8", at::kChar},
    {"U8", at::kByte},    {"BOOL", at::kBool},
};

at::ScalarType dtype_from_string(const std::string& s, const std::string& origin, const std::string& key) {
  for (const auto& d : kDtypes)
    if (s == d.name) return d.type;
  throw Error(origin + ": tensor '" + key + "' has unsupported dtype '" + s +
              "' (supported: F64 F32 F16 BF16 I64 I32 I16 I8 U8 BOOL)");
}

}  // namespace

std::string safetensors_dtype(at::ScalarType type) {
  for (const auto& d : kDtypes)
    if (type == d.type) return d.name;
  throw Error(std::string("safetensors: unsupported dtype ") + c10::toString(type));
}

TensorFile parse_safetensors(const std::string& bytes, const std::string& origin) {
  // Header length, then the header itself.
  if (bytes.size() < 8) throw Error(origin + ": not a safetensors file (shorter than the 8-byte header length)");
  uint64_t header_len = 0;
  std::memcpy(&header_len, bytes.data(), 8);
  if (header_len > kMaxHeaderBytes || header_len > bytes.size() - 8)
    throw Error(origin + ": corrupt safetensors header length " + std::to_string(header_len) + " for a file of " +
                std::to_string(bytes.size()) + " bytes (truncated or not a safetensors file)");
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<long>(header_len));
  } catch (const nlohmann::json::exception& e) {
    throw Error(origin + ": safetensors header is not valid JSON (" + std::string(e.what()) + ")");
  }
  if (!header.is_object()) throw Error(origin + ": safetensors header is not a JSON object");

  // Each entry: dtype, shape and data offsets, checked against the buffer.
  const uint64_t data_len = bytes.size() - 8 - header_len;
  const char* data = bytes.data() + 8 + header_len;
  TensorFile out;
  std::vector<std::pair<uint64_t, uint64_t>> ranges;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& key = it.key();
    const auto& v = it.value();
    if (key == "__metadata__") {
      if (!v.is_object()) throw Error(origin + ": __metadata__ must be an object of strings");
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string()) throw Error(origin + ": __metadata__ value '" + m.key() + "' is not a string");
        out.metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    if (!v.is_object() || !v.contains("dtype") || !v.contains("shape") || !v.contains("data_offsets") ||
        !v["dtype"].is_string() || !v["shape"].is_array() || !v["data_offsets"].is_array() ||
        v["data_offsets"].size() != 2)
      throw Error(origin + ": tensor '" + key + "' needs dtype (string), shape (array) and data_offsets ([begin, end])");
    const at::ScalarType type = dtype_from_string(v["dtype"].get<std::string>(), origin, key);
    std::vector<int64_t> shape;
    uint64_t numel = 1;
    for (const auto& d : v["shape"]) {
      if (!d.is_number_unsigned()) throw Error(origin + ": tensor '" + key + "' has a non-integer or negative dimension");
      const uint64_t n = d.get<uint64_t>();
      if (n != 0 && numel > std::numeric_limits<uint64_t>::max() / n / 8)
        throw Error(origin + ": tensor '" + key + "' shape is too large");
      numel *= n;
      shape.push_back(static_cast<int64_t>(n));
    }
    const auto& off = v["data_offsets"];
    if (!off[0].is_number_unsigned() || !off[1].is_number_unsigned())
      throw Error(origin + ": tensor '" + key + "' data_offsets must be non-negative integers");
    const uint64_t begin = off[0].get<uint64_t>(), end = off[1].get<uint64_t>();
    if (begin > end || end > data_len)
      throw Error(origin + ": tensor '" + key + "' data_offsets [" + std::to_string(begin) + ", " +
                  std::to_string(end) + "] lie outside the " + std::to_string(data_len) +
                  "-byte data section (truncated file?)");
    const uint64_t expected = numel * c10::elementSize(type);
    if (end - begin != expected)
      throw Error(origin + ": tensor '" + key + "' shape needs " + std::to_string(expected) + " bytes but its offsets span " +
                  std::to_string(end - begin));
    ranges.emplace_back(begin, end);
    at::Tensor t = at::empty(shape, at::TensorOptions().dtype(type));
    if (expected) std::memcpy(t.data_ptr(), data + begin, expected);
    out.tensors.emplace(key, std::move(t));
  }

  // The tensors must tile the data section without overlap (as the reference reader requires).
  std::sort(ranges.begin(), ranges.end());
  uint64_t cursor = 0;
  for (const auto& r : ranges) {
    if (r.first != cursor)
      throw Error(origin + ": tensor data ranges overlap or leave a gap at byte " + std::to_string(cursor));
    cursor = r.second;
  }
  if (cursor != data_len)
    throw Error(origin + ": " + std::to_string(data_len - cursor) + " trailing bytes after the last tensor");
  return out;
}

TensorFile read_safetensors(const std::string& path) { return parse_safetensors(read_file(path), path); }

std::string serialize_safetensors(const TensorFile& file) {
  // Header: entries in key order, offsets assigned in the same order.
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!file.metadata.empty()) header["__metadata__"] = file.metadata;
  std::vector<at::Tensor> blobs;
  uint64_t offset = 0;
  for (const auto& [key, tensor] : file.tensors) {
    if (!tensor.defined()) throw Error("safetensors: tensor '" + key + "' is undefined");
    at::Tensor t = tensor.detach().to(at::kCPU).contiguous();
    const uint64_t n = static_cast<uint64_t>(t.numel()) * t.element_size();
    header[key] = {{"dtype", safetensors_dtype(t.scalar_type())},
                   {"shape", t.sizes().vec()},
                   {"data_offsets", {offset, offset + n}}};
    offset += n;
    blobs.push_back(std::move(t));
  }
  std::string h = header.dump();
  // Pad the header with spaces so the data section starts 8-byte aligned, as other writers do.
  h.append((8 - h.size() % 8) % 8, ' ');
  std::string out;
  out.reserve(8 + h.size() + offset);
  const uint64_t hl = h.size();
  out.append(reinterpret_cast<const char*>(&hl), 8);
  out += h;
  for (const auto& t : blobs)
    out.append(static_cast<const char*>(t.data_ptr()), static_cast<size_t>(t.numel()) * t.element_size());
  return out;
}

void write_safetensors(const std::string& path, const TensorFile& file) {
  write_file_atomic(path, serialize_safetensors(file));
}

}  // namespace mvam::core
