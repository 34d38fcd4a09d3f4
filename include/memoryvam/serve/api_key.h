#pragma once
// The server's API key: read from a file (never from the command line, where `ps` shows it), compared in constant
// time, never logged.
//
//   const std::string key = read_api_key_file("/etc/memoryvam/key");        // trailing newline stripped
//   if (!authorized(request_authorization_header, key)) ... 401 ...
#include <string>
#include <string_view>

namespace mvam::serve {

/// The file's contents without surrounding whitespace; throws mvam::Error when it is unreadable or empty.
std::string read_api_key_file(const std::string& path);

/// Compares in time that depends only on the lengths, not on where the strings differ.
bool constant_time_equal(std::string_view a, std::string_view b);

/// Whether an `Authorization` header value is "Api-Key <key>" (openpi's scheme) for `key`. An empty `key` means
/// no key is configured: everything is authorized.
bool authorized(std::string_view authorization_header, const std::string& key);

}  // namespace mvam::serve
