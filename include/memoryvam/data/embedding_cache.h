#pragma once
// The per-frame embedding cache the paper precomputes: for every demo of a dataset file, the frozen frame
// encoder's embeddings of its agentview frames, [T, D_clip] float32, stored as safetensors next to the dataset.
//
//   bowl_x3.hdf5  →  bowl_x3.embeddings.safetensors
//     tensors   "demo_0" [T_0, D], "demo_1" [T_1, D], ...  (the dataset's demo group names)
//     metadata  format = "memoryvam-embeddings-v1", encoder = FrameEncoder::name(), dim, num_demos,
//               dataset = the dataset's file name
//
// The data area only stores and checks caches; `memoryvam embed` (train::embed_dataset) computes them.
#include <cstdint>
#include <map>
#include <string>

#include <ATen/core/Tensor.h>

namespace mvam::data {

struct EmbeddingCache {
  /// The frame encoder that produced the embeddings (FrameEncoder::name()).
  std::string encoder;
  /// Demo group name → embeddings [T, D] float32.
  std::map<std::string, at::Tensor> demos;
  /// D (0 when empty).
  int64_t dim() const;
};

/// FILE.hdf5 → FILE.embeddings.safetensors (any other extension: FILE + ".embeddings.safetensors").
std::string embedding_cache_path(const std::string& dataset_path);

/// Writes atomically. Throws mvam::Error when a demo's tensor is not [T, D] with one D for all.
void write_embedding_cache(const std::string& path, const EmbeddingCache& cache, const std::string& dataset_name);

/// Reads a cache. When `expected_encoder` is non-empty and differs from the stored encoder name, throws
/// mvam::Error telling the user to rebuild it with `memoryvam embed`. A missing file is an mvam::Error with the
/// same advice.
EmbeddingCache read_embedding_cache(const std::string& path, const std::string& expected_encoder = "");

}  // namespace mvam::data
