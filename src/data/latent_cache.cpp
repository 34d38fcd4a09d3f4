#include "memoryvam/data/latent_cache.h"

#include <chrono>
#include <filesystem>

#include <ATen/ATen.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"

namespace mvam::data {

namespace {
constexpr const char* kLatentFormat = "memoryvam-latents-v1";
}

std::string latent_cache_path(const std::string& dataset_path) {
  std::filesystem::path p(dataset_path);
  if (p.extension() == ".hdf5" || p.extension() == ".h5") p.replace_extension("");
  return p.string() + ".latents.safetensors";
}

std::string dataset_fingerprint(const std::string& dataset_path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const auto size = fs::file_size(dataset_path, ec);
  if (ec) throw Error(dataset_path + ": cannot read the dataset file (" + ec.message() + ")");
  const auto mtime = fs::last_write_time(dataset_path, ec);
  if (ec) throw Error(dataset_path + ": cannot read the dataset file's time (" + ec.message() + ")");
  const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(mtime.time_since_epoch()).count();
  return std::to_string(size) + ":" + std::to_string(ns);
}

void write_latent_cache(const std::string& path, const LatentCache& cache) {
  core::TensorFile f;
  for (const auto& [name, t] : cache.demos) {
    if (t.dim() != 4) throw Error("latent cache: demo '" + name + "' latents must be [T, C, h, w]");
    f.tensors[name] = t.to(at::kFloat).contiguous();
  }
  f.metadata = {{"format", kLatentFormat}, {"autoencoder", cache.autoencoder}, {"dataset", cache.dataset}};
  core::write_safetensors(path, f);
}

std::optional<LatentCache> read_latent_cache(const std::string& path) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  core::TensorFile f = core::read_safetensors(path);
  auto fmt = f.metadata.find("format");
  if (fmt == f.metadata.end() || fmt->second != kLatentFormat)
    throw Error(path + ": not a memoryvam latent cache (format is not " + std::string(kLatentFormat) +
                "); move it away, it is rebuilt on the next training run");
  LatentCache c;
  c.autoencoder = f.metadata.count("autoencoder") ? f.metadata.at("autoencoder") : "";
  c.dataset = f.metadata.count("dataset") ? f.metadata.at("dataset") : "";
  for (auto& [name, t] : f.tensors) {
    if (t.dim() != 4 || t.scalar_type() != at::kFloat)
      throw Error(path + ": demo '" + name + "' latents are not float32 [T, C, h, w]; delete the file to rebuild it");
    c.demos[name] = t;
  }
  return c;
}

}  // namespace mvam::data
