#pragma once
// The temporaries of write-then-rename outputs (AtomicFile, the HDF5 DatasetWriter) are "<path>.tmp.<pid>"; a
// process killed mid-write (SIGKILL, a crash) leaves one behind. The next writer into the same folder removes those
// whose process is gone.
#include <string>

namespace mvam::core {

/// "<path>.tmp.<this process's pid>".
std::string temp_path(const std::string& path);

/// Deletes files named "<anything>.tmp.<pid>" in `folder` whose pid is not a running process. Returns how many.
/// (A pid reused by an unrelated process keeps its file: the check errs on the side of keeping.)
int remove_stale_temporaries(const std::string& folder);

}  // namespace mvam::core
