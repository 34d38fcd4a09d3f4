// libFuzzer target: core::parse_safetensors on arbitrary bytes must either return a valid file or throw mvam::Error
// (never crash, leak, read out of bounds or hang). Built and run by scripts/fuzz_readers.sh.
#include <cstddef>
#include <cstdint>
#include <string>

#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const auto f = mvam::core::parse_safetensors(std::string(reinterpret_cast<const char*>(data), size), "fuzz");
    // Touch every tensor's bytes so a wrong offset shows under ASan.
    for (const auto& [name, t] : f.tensors)
      if (t.numel() > 0) (void)t.sum();
  } catch (const mvam::Error&) {
  }
  return 0;
}
