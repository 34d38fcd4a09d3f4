#pragma once
// Input paths must name regular files: a folder, a device such as /dev/zero or a FIFO would otherwise be read
// forever or block. read_file (atomic_file.h), the HDF5 dataset reader and the config loader check with this.
#include <string>

namespace mvam::core {

/// Throws mvam::Error naming the path unless it is an existing regular file (or a link to one).
void require_regular_file(const std::string& path);

}  // namespace mvam::core
