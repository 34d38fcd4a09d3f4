#include "memoryvam/data/embedding_cache.h"

#include <filesystem>

#include <ATen/ATen.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"

namespace mvam::data {

namespace {
constexpr const char* kEmbeddingFormat = "memoryvam-embeddings-v1";
}

int64_t EmbeddingCache::dim() const { return demos.empty() ? 0 : demos.begin()->second.size(-1); }

std::string embedding_cache_path(const std::string& dataset_path) {
  std::filesystem::path p(dataset_path);
  if (p.extension() == ".hdf5" || p.extension() == ".h5") p.replace_extension("");
  return p.string() + ".embeddings.safetensors";
}

void write_embedding_cache(const std::string& path, const EmbeddingCache& cache, const std::string& dataset_name) {
  core::TensorFile f;
  int64_t dim = -1;
  for (const auto& [name, t] : cache.demos) {
    if (t.dim() != 2) throw Error("embedding cache: demo '" + name + "' embeddings must be [T, D]");
    if (dim >= 0 && t.size(1) != dim) throw Error("embedding cache: demo '" + name + "' has a different width D");
    dim = t.size(1);
    f.tensors[name] = t.to(at::kFloat).contiguous();
  }
  f.metadata = {{"format", kEmbeddingFormat},
                {"encoder", cache.encoder},
                {"dim", std::to_string(std::max<int64_t>(dim, 0))},
                {"num_demos", std::to_string(cache.demos.size())},
                {"dataset", dataset_name}};
  core::write_safetensors(path, f);
}

EmbeddingCache read_embedding_cache(const std::string& path, const std::string& expected_encoder) {
  if (!std::filesystem::exists(path))
    throw Error(path + ": no embedding cache; run `memoryvam embed --data <dataset>.hdf5` first");
  core::TensorFile f = core::read_safetensors(path);
  auto fmt = f.metadata.find("format");
  if (fmt == f.metadata.end() || fmt->second != kEmbeddingFormat)
    throw Error(path + ": not a memoryvam embedding cache (format is not " + std::string(kEmbeddingFormat) + ")");
  EmbeddingCache cache;
  cache.encoder = f.metadata.count("encoder") ? f.metadata.at("encoder") : "";
  if (!expected_encoder.empty() && cache.encoder != expected_encoder)
    throw Error(path + ": embeddings were made by '" + cache.encoder + "' but this config uses '" + expected_encoder +
                "'; rebuild them with `memoryvam embed`");
  for (auto& [name, t] : f.tensors) {
    if (t.dim() != 2) throw Error(path + ": demo '" + name + "' embeddings are not [T, D]");
    cache.demos[name] = t.to(at::kFloat);
  }
  return cache;
}

}  // namespace mvam::data
