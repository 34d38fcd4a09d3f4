#pragma once
// The one exception type memoryvam throws for bad input or bad state.
// Its message is a single line that names the offending thing and, where possible, the fix.
#include <stdexcept>
#include <string>

namespace mvam {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace mvam
