#include "memoryvam/serve/api_key.h"

#include <fstream>
#include <sstream>

#include "memoryvam/core/error.h"

namespace mvam::serve {

std::string read_api_key_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("--api-key-file " + path + ": cannot read the file");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string key = ss.str();
  const auto first = key.find_first_not_of(" \t\r\n");
  if (first == std::string::npos)
    throw Error("--api-key-file " + path + ": the file is empty: write the key on one line");
  key = key.substr(first, key.find_last_not_of(" \t\r\n") - first + 1);
  if (key.find_first_of(" \t\r\n") != std::string::npos)
    throw Error("--api-key-file " + path + ": the key contains whitespace: write one key on one line");
  return key;
}

bool constant_time_equal(std::string_view a, std::string_view b) {
  // Every byte of the expected key is read whatever the input, so the time leaks neither a prefix match nor where
  // the first difference is; only the length of `a` (the expected key) shapes the loop.
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < a.size(); ++i) {
    const unsigned char other = b.empty() ? 0 : static_cast<unsigned char>(b[i % b.size()]);
    diff |= static_cast<unsigned char>(a[i]) ^ other;
  }
  return diff == 0;
}

bool authorized(std::string_view header, const std::string& key) {
  if (key.empty()) return true;
  static constexpr std::string_view kScheme = "Api-Key ";
  const bool scheme_ok = header.size() >= kScheme.size() && header.substr(0, kScheme.size()) == kScheme;
  const std::string_view given = scheme_ok ? header.substr(kScheme.size()) : std::string_view{};
  // Compare even when the scheme is wrong, so a missing scheme takes the same time as a wrong key.
  const bool key_ok = constant_time_equal(key, given);
  return scheme_ok && key_ok;
}

}  // namespace mvam::serve
