#include "memoryvam/serve/wire/msgpack_numpy.h"

#include <limits>

namespace mvam::serve::wire {

int64_t NdArray::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

NdArray NdArray::float32(std::vector<int64_t> shape, const std::vector<float>& values) {
  NdArray a;
  a.dtype = "<f4";
  a.shape = std::move(shape);
  if (a.numel() != static_cast<int64_t>(values.size()))
    throw Error("NdArray::float32: " + std::to_string(values.size()) + " values for shape " + shape_string(a.shape));
  a.data.resize(values.size() * sizeof(float));
  std::memcpy(a.data.data(), values.data(), a.data.size());  // little-endian hosts only (x86, arm64)
  return a;
}

NdArray NdArray::uint8(std::vector<int64_t> shape, std::vector<uint8_t> bytes) {
  NdArray a;
  a.dtype = "|u1";
  a.shape = std::move(shape);
  if (a.numel() != static_cast<int64_t>(bytes.size()))
    throw Error("NdArray::uint8: " + std::to_string(bytes.size()) + " bytes for shape " + shape_string(a.shape));
  a.data = std::move(bytes);
  return a;
}

std::string shape_string(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

int64_t dtype_itemsize(const std::string& dtype, const std::string& key) {
  // numpy writes "|" for byte-sized types and "<" for little-endian; "=" is native (little-endian here).
  if (dtype.size() >= 3) {
    const char order = dtype[0], kind = dtype[1];
    const std::string digits = dtype.substr(2);
    const bool known_kind = kind == 'f' || kind == 'i' || kind == 'u' || kind == 'b';
    if ((order == '<' || order == '|' || order == '=') && known_kind &&
        (digits == "1" || digits == "2" || digits == "4" || digits == "8")) {
      const int64_t size = digits[0] - '0';
      if (!(kind == 'f' && size == 1) && !(kind == 'b' && size != 1)) return size;
    }
    if (order == '>')
      throw Error(key + ": big-endian dtype \"" + dtype + "\" is not accepted: send little-endian arrays "
                  "(arr.astype(arr.dtype.newbyteorder('<')))");
  }
  throw Error(key + ": unsupported dtype \"" + dtype + "\": send uint8 images and float32/float64 state "
              "(numpy dtype strings such as \"|u1\", \"<f4\")");
}

bool read_text(const msgpack::object& o, std::string& out) {
  if (o.type == msgpack::type::STR) {
    out.assign(o.via.str.ptr, o.via.str.size);
    return true;
  }
  if (o.type == msgpack::type::BIN) {
    out.assign(o.via.bin.ptr, o.via.bin.size);
    return true;
  }
  return false;
}

const msgpack::object* map_find(const msgpack::object& o, const std::string& key) {
  if (o.type != msgpack::type::MAP) return nullptr;
  std::string k;
  for (uint32_t i = 0; i < o.via.map.size; ++i)
    if (read_text(o.via.map.ptr[i].key, k) && k == key) return &o.via.map.ptr[i].val;
  return nullptr;
}

bool is_ndarray(const msgpack::object& o) { return map_find(o, "__ndarray__") != nullptr; }
bool is_npgeneric(const msgpack::object& o) { return map_find(o, "__npgeneric__") != nullptr; }

NdArray read_ndarray(const msgpack::object& o, const std::string& key) {
  if (!is_ndarray(o))
    throw Error(key + ": expected a numpy array (a msgpack_numpy map with \"__ndarray__\"): pack it with "
                "openpi's msgpack_numpy or scripts/msgpack_numpy.py");
  const msgpack::object* data = map_find(o, "data");
  const msgpack::object* dtype = map_find(o, "dtype");
  const msgpack::object* shape = map_find(o, "shape");
  if (!data || !dtype || !shape)
    throw Error(key + ": numpy array map lacks " + std::string(!data ? "\"data\"" : !dtype ? "\"dtype\"" : "\"shape\"") +
                ": pack it with msgpack_numpy");
  NdArray a;
  if (!read_text(*dtype, a.dtype)) throw Error(key + ": \"dtype\" must be a numpy dtype string such as \"|u1\"");
  const int64_t itemsize = dtype_itemsize(a.dtype, key);
  if (shape->type != msgpack::type::ARRAY) throw Error(key + ": \"shape\" must be a list of sizes");
  if (shape->via.array.size > 8) throw Error(key + ": " + std::to_string(shape->via.array.size) + "-d array; at most 8 dims");
  // Sizes are checked one by one against the data actually sent, so no product can overflow.
  const int64_t nbytes = data->type == msgpack::type::BIN ? data->via.bin.size : -1;
  if (nbytes < 0) throw Error(key + ": \"data\" must be bytes (arr.tobytes())");
  int64_t numel = 1;
  for (uint32_t i = 0; i < shape->via.array.size; ++i) {
    const msgpack::object& d = shape->via.array.ptr[i];
    if (d.type != msgpack::type::POSITIVE_INTEGER) throw Error(key + ": \"shape\" entries must be non-negative integers");
    if (d.via.u64 > static_cast<uint64_t>(std::numeric_limits<int32_t>::max()))
      throw Error(key + ": shape entry " + std::to_string(d.via.u64) + " is too large");
    a.shape.push_back(static_cast<int64_t>(d.via.u64));
    numel *= a.shape.back();
    if (numel * itemsize > nbytes && numel > 0)
      throw Error(key + ": shape " + shape_string(a.shape) + "... needs more than the " + std::to_string(nbytes) +
                  " data bytes sent: data must be arr.tobytes() of a C-contiguous array");
  }
  if (numel * itemsize != nbytes)
    throw Error(key + ": shape " + shape_string(a.shape) + " of " + a.dtype + " needs " +
                std::to_string(numel * itemsize) + " bytes but data holds " + std::to_string(nbytes) +
                ": data must be arr.tobytes() of a C-contiguous array");
  a.data.assign(reinterpret_cast<const uint8_t*>(data->via.bin.ptr),
                reinterpret_cast<const uint8_t*>(data->via.bin.ptr) + nbytes);
  return a;
}

namespace {
// The value inside a numpy scalar map, or the object itself.
const msgpack::object& scalar_value(const msgpack::object& o, const std::string& key) {
  if (!is_npgeneric(o)) return o;
  const msgpack::object* v = map_find(o, "data");
  if (!v) throw Error(key + ": numpy scalar map lacks \"data\"");
  return *v;
}
}  // namespace

bool read_bool(const msgpack::object& o, const std::string& key) {
  const msgpack::object& v = scalar_value(o, key);
  if (v.type == msgpack::type::BOOLEAN) return v.via.boolean;
  if (v.type == msgpack::type::POSITIVE_INTEGER && v.via.u64 <= 1) return v.via.u64 == 1;
  throw Error(key + ": expected true or false");
}

double read_number(const msgpack::object& o, const std::string& key) {
  const msgpack::object& v = scalar_value(o, key);
  switch (v.type) {
    case msgpack::type::POSITIVE_INTEGER: return static_cast<double>(v.via.u64);
    case msgpack::type::NEGATIVE_INTEGER: return static_cast<double>(v.via.i64);
    case msgpack::type::FLOAT32:
    case msgpack::type::FLOAT64: return v.via.f64;
    default: throw Error(key + ": expected a number");
  }
}

}  // namespace mvam::serve::wire
