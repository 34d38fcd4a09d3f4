#pragma once
// openpi's msgpack_numpy convention for numpy values inside msgpack, without numpy or libtorch:
//
//   ndarray  {"__ndarray__": true, "data": <bin, C order>, "dtype": "<f4", "shape": [H_a, 7]}
//   scalar   {"__npgeneric__": true, "data": 0.25, "dtype": "<f8"}
//
// openpi packs the four map keys as msgpack *bin* (Python bytes keys) and unpacks with an object_hook that looks
// for bytes keys, so what we send uses bin keys (an openpi client then sees numpy arrays); what we read accepts
// bin or str keys (hand-written clients send str).
//
//   NdArray a = NdArray::float32({8, 7}, values);
//   pack_ndarray(packer, a);                                 // into any msgpack::packer<Stream>
//   NdArray b = read_ndarray(obj, "observation/image");      // throws mvam::Error naming the key
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include <msgpack.hpp>

#include "memoryvam/core/error.h"

namespace mvam::serve::wire {

/// A numpy array as bytes: dtype string (numpy's `dtype.str`), shape, C-order data.
struct NdArray {
  std::string dtype;             ///< e.g. "|u1", "<f4", "<f8", "<i8", "|b1"
  std::vector<int64_t> shape;    ///< empty = 0-d
  std::vector<uint8_t> data;     ///< numel × itemsize bytes, little-endian

  int64_t numel() const;
  /// [shape] float32 from values (numel must match).
  static NdArray float32(std::vector<int64_t> shape, const std::vector<float>& values);
  /// [shape] uint8 from bytes (numel must match).
  static NdArray uint8(std::vector<int64_t> shape, std::vector<uint8_t> bytes);
};

/// Writes "[8, 7]" (for error messages).
std::string shape_string(const std::vector<int64_t>& shape);

/// Bytes per element of a numpy dtype string this codec understands ("|u1", "|i1", "|b1", "<i2", "<u2", "<f2",
/// "<i4", "<u4", "<f4", "<i8", "<u8", "<f8"); throws mvam::Error for others (big-endian, complex, object, ...).
int64_t dtype_itemsize(const std::string& dtype, const std::string& key);

/// Reads a msgpack string or bin as text (map keys, dtype strings, prompts); false when it is neither.
bool read_text(const msgpack::object& o, std::string& out);
/// Finds `key` (str or bin) in a msgpack map; nullptr when absent or `o` is not a map.
const msgpack::object* map_find(const msgpack::object& o, const std::string& key);
/// Whether `o` is an openpi ndarray / numpy-scalar map.
bool is_ndarray(const msgpack::object& o);
bool is_npgeneric(const msgpack::object& o);

/// Decodes an ndarray map, checking that data holds exactly numel × itemsize bytes; `key` names the field in
/// errors ("observation/image: ...").
NdArray read_ndarray(const msgpack::object& o, const std::string& key);
/// A bool from a msgpack bool, an integer 0/1 or a numpy bool scalar; throws naming `key` otherwise.
bool read_bool(const msgpack::object& o, const std::string& key);
/// A number from a msgpack int/float or a numpy scalar; throws naming `key` otherwise.
double read_number(const msgpack::object& o, const std::string& key);

/// Packs a map key or dtype the way openpi does (bin), and the ndarray map itself.
template <typename Stream>
void pack_bin_key(msgpack::packer<Stream>& pk, const char* key) {
  const uint32_t n = static_cast<uint32_t>(std::strlen(key));
  pk.pack_bin(n);
  pk.pack_bin_body(key, n);
}

template <typename Stream>
void pack_ndarray(msgpack::packer<Stream>& pk, const NdArray& a) {
  pk.pack_map(4);
  pack_bin_key(pk, "__ndarray__");
  pk.pack_true();
  pack_bin_key(pk, "data");
  pk.pack_bin(static_cast<uint32_t>(a.data.size()));
  pk.pack_bin_body(reinterpret_cast<const char*>(a.data.data()), static_cast<uint32_t>(a.data.size()));
  pack_bin_key(pk, "dtype");
  pk.pack(a.dtype);  // numpy's dtype.str is a Python str: msgpack str
  pack_bin_key(pk, "shape");
  pk.pack_array(static_cast<uint32_t>(a.shape.size()));
  for (int64_t d : a.shape) pk.pack(d);
}

}  // namespace mvam::serve::wire
