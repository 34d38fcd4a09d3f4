#include "memoryvam/core/metrics.h"

#include <nlohmann/json.hpp>

#include "memoryvam/core/error.h"

namespace mvam::core {

MetricsWriter::MetricsWriter(const std::string& path) : path_(path), out_(path, std::ios::app) {
  if (!out_) throw Error(path + ": cannot open the metrics file for appending");
}

void MetricsWriter::log(int64_t step, const std::map<std::string, double>& values) {
  nlohmann::ordered_json j;
  j["step"] = step;
  for (const auto& [k, v] : values) j[k] = v;
  out_ << j.dump() << '\n';
  out_.flush();
}

}  // namespace mvam::core
