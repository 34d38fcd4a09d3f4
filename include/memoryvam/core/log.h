#pragma once
// Logging through spdlog. init_logging() reads MVAM_LOG_LEVEL (trace, debug, info, warn, error; default info).
// Library code logs with spdlog::info(...) etc.; a run can also copy its log into its output folder.
#include <string>

namespace mvam::core {

void init_logging();
/// Adds a file sink (appending) next to the console, e.g. <run_dir>/log.txt.
void add_log_file(const std::string& path);

}  // namespace mvam::core
