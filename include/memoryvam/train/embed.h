#pragma once
// `memoryvam embed --data FILE.hdf5`: the embedding cache (data/embedding_cache.h) of a dataset, computed with
// the preset's frozen frame encoder over every demo's agentview frames.
//
//   auto path = mvam::train::embed_dataset(cfg, "data/bowl_x3.hdf5");   // → data/bowl_x3.embeddings.safetensors
#include <cstdint>
#include <string>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/core/config.h"
#include "memoryvam/data/embedding_cache.h"

namespace mvam::train {

/// Embeds every demo of `dataset_path` with `encoder` in batches of `batch` frames. Returns the cache.
data::EmbeddingCache embed_demos(const std::string& dataset_path, const backbone::FrameEncoder& encoder,
                                 int64_t batch = 64);

/// Builds the preset's frame encoder, embeds the dataset and writes the cache to `out_path` (default: next to
/// the dataset, data::embedding_cache_path). Returns the path written.
std::string embed_dataset(const core::Config& cfg, const std::string& dataset_path, const std::string& out_path = "");

}  // namespace mvam::train
