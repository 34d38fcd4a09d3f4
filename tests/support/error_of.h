#pragma once
// The message of the mvam::Error a call throws, or "" when it throws none: tests check that an error names the
// thing and the fix.
#include <functional>
#include <string>

#include "memoryvam/core/error.h"

namespace mvam::test {

inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const mvam::Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace mvam::test
