// libFuzzer target: core::Config::from_string on arbitrary text, then typed reads and a --set, must either work or
// throw mvam::Error. Built and run by scripts/fuzz_readers.sh.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    auto c = mvam::core::Config::from_string(text, "fuzz.toml");
    (void)c.get_or<int64_t>("recap.num_layers", 0);
    (void)c.get_or<double>("stage2.lr", 0.0);
    (void)c.get_or<std::string>("run.backbone", "");
    (void)c.get_or<std::vector<int64_t>>("unet.channel_mult", {});
    c.set("recap.num_layers=3", /*allow_new=*/true);
    (void)c.to_toml();
  } catch (const mvam::Error&) {
  }
  return 0;
}
