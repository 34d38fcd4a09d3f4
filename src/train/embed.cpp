#include "memoryvam/train/embed.h"

#include <filesystem>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/data/hdf5_dataset.h"

namespace mvam::train {

data::EmbeddingCache embed_demos(const std::string& dataset_path, const backbone::FrameEncoder& encoder, int64_t batch) {
  if (batch < 1) throw Error("embed: batch must be >= 1");
  data::DatasetReader reader(dataset_path);
  data::EmbeddingCache cache;
  cache.encoder = encoder.name();
  core::Progress bar("embed " + std::filesystem::path(dataset_path).filename().string(), reader.size(), "demo");
  torch::NoGradGuard no_grad;
  for (int64_t i = 0; i < reader.size(); ++i) {
    data::Episode ep = reader.read(i);
    const int64_t T = ep.length();
    // The encoder takes the dataset's uint8 [B, H, W, 3] frames directly.
    std::vector<at::Tensor> parts;
    for (int64_t s = 0; s < T; s += batch) parts.push_back(encoder.encode(ep.agentview_rgb.narrow(0, s, std::min(batch, T - s))));
    cache.demos[reader.info().demos[static_cast<size_t>(i)]] = at::cat(parts, 0).to(at::kCPU, at::kFloat).contiguous();
    bar.update(1);
  }
  bar.finish();
  return cache;
}

std::string embed_dataset(const core::Config& cfg, const std::string& dataset_path, const std::string& out_path) {
  const c10::Device device = core::device_from_config(cfg);  // a GPU that is not there fails here, by name
  auto encoder = backbone::make_frame_encoder(cfg);
  encoder->to(device);
  const std::string out = out_path.empty() ? data::embedding_cache_path(dataset_path) : out_path;
  data::EmbeddingCache cache = embed_demos(dataset_path, *encoder);
  data::write_embedding_cache(out, cache, std::filesystem::path(dataset_path).filename().string());
  spdlog::info("embed: {} demos of {} -> {} ({}, D = {})", cache.demos.size(), dataset_path, out, cache.encoder, cache.dim());
  return out;
}

}  // namespace mvam::train
