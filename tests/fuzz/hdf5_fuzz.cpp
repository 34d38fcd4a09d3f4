// libFuzzer target: the HDF5 episode reader (data::DatasetReader) on arbitrary file contents must either read
// episodes or throw mvam::Error. The bytes go to a temporary file, since the reader opens paths as users give them.
// Built and run by scripts/fuzz_readers.sh; HDF5 itself is Debian's uninstrumented library.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

#include "memoryvam/core/error.h"
#include "memoryvam/data/hdf5_dataset.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = "/tmp/mvam_hdf5_fuzz_" + std::to_string(::getpid()) + ".hdf5";
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  try {
    mvam::data::DatasetReader reader(path);
    for (int64_t i = 0; i < reader.size() && i < 4; ++i) (void)reader.read(i);
  } catch (const mvam::Error&) {
  }
  return 0;
}
