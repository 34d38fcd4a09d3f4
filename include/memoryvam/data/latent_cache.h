#pragma once
// The frozen autoencoder's latents of every agentview frame of a dataset, stored next to it so that a training
// process after the first loads them instead of decoding and encoding every image again (minutes per process on
// the 2-core machine).
//
//   bowl_x3.hdf5  →  bowl_x3.latents.safetensors
//     tensors   "demo_0" [T_0, C, h, w], "demo_1" [T_1, C, h, w], ...  (the dataset's demo group names)
//     metadata  format = "memoryvam-latents-v1", autoencoder = core::module_fingerprint of the autoencoder plus
//               its image size, dataset = dataset_fingerprint of the file it came from
//
// A cache is used only when both fingerprints match; train::TrainingData::load rebuilds a stale or foreign one
// and says so. The data area only stores and checks caches.
#include <map>
#include <optional>
#include <string>

#include <ATen/core/Tensor.h>

namespace mvam::data {

struct LatentCache {
  std::string autoencoder;  ///< fingerprint of the autoencoder that produced the latents
  std::string dataset;      ///< dataset_fingerprint of the source file
  std::map<std::string, at::Tensor> demos;  ///< demo group name → latents [T, C, h, w] float32
};

/// FILE.hdf5 → FILE.latents.safetensors (any other extension: FILE + ".latents.safetensors").
std::string latent_cache_path(const std::string& dataset_path);

/// The dataset file's size and modification time, "<bytes>:<mtime ns>": any rewrite of the file changes it.
/// Throws mvam::Error when the file does not exist.
std::string dataset_fingerprint(const std::string& dataset_path);

/// Writes atomically. Throws mvam::Error when a demo's latents are not [T, C, h, w].
void write_latent_cache(const std::string& path, const LatentCache& cache);

/// Reads a cache; nullopt when there is no file. Throws mvam::Error for a file that is not a latent cache.
std::optional<LatentCache> read_latent_cache(const std::string& path);

}  // namespace mvam::data
