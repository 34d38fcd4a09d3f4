#pragma once
// Where the CLIP golden files live (scripts/golden/clip_golden.py writes them).
#include <string>

namespace mvam::test {

inline const std::string kClipGoldenDir = std::string(MVAM_TEST_DATA_DIR) + "/golden/clip/";

}  // namespace mvam::test
