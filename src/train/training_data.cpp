#include "memoryvam/train/training_data.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <optional>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/fingerprint.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/data/embedding_cache.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/data/latent_cache.h"
#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/memory/history_cache.h"
#include "memoryvam/memory/recap_compressor.h"

namespace mvam::train {

namespace fs = std::filesystem;

at::Tensor frames_for_autoencoder(const at::Tensor& frames, int64_t size) {
  if (frames.dim() != 4 || frames.size(3) != 3 || frames.scalar_type() != at::kByte)
    throw Error("frames_for_autoencoder: frames must be uint8 [N, H, W, 3], got " + c10::str(frames.sizes()));
  at::Tensor x = frames.permute({0, 3, 1, 2}).to(at::kFloat).div(127.5).sub(1.0);
  if (x.size(2) != size || x.size(3) != size)
    x = torch::nn::functional::interpolate(
        x, torch::nn::functional::InterpolateFuncOptions().size(std::vector<int64_t>{size, size}).mode(torch::kArea));
  return x.contiguous();
}

std::vector<std::string> expand_dataset_paths(const std::vector<std::string>& paths) {
  std::vector<std::string> out;
  for (const auto& p : paths) {
    if (fs::is_directory(p)) {
      std::vector<std::string> found;
      for (const auto& e : fs::directory_iterator(p))
        if (e.path().extension() == ".hdf5") found.push_back(e.path().string());
      std::sort(found.begin(), found.end());
      if (found.empty()) throw Error(p + ": no .hdf5 datasets in this folder; run `memoryvam collect` first");
      out.insert(out.end(), found.begin(), found.end());
    } else {
      if (!fs::exists(p)) throw Error(p + ": dataset file not found");
      out.push_back(p);
    }
  }
  if (out.empty()) throw Error("no datasets given; pass --data FILE.hdf5 (or a folder of them)");
  return out;
}

void TrainingData::add(TrainingEpisode episode) {
  episodes_.push_back(std::move(episode));
  // Sorted vocabulary, ids re-derived: the ids do not depend on the order files were given in.
  if (std::find(instructions_.begin(), instructions_.end(), episodes_.back().instruction) == instructions_.end()) {
    instructions_.push_back(episodes_.back().instruction);
    std::sort(instructions_.begin(), instructions_.end());
  }
  for (auto& e : episodes_)
    e.instruction_id = std::find(instructions_.begin(), instructions_.end(), e.instruction) - instructions_.begin();
}

TrainingData TrainingData::load(const std::vector<std::string>& files, const TrainingDataOptions& options,
                                backbone::ImageAutoencoder* autoencoder) {
  TrainingData data;
  torch::NoGradGuard no_grad;
  const std::string ae_fingerprint =
      autoencoder ? core::module_fingerprint(**autoencoder) + "@" + std::to_string((*autoencoder)->options.image_size())
                  : "";
  for (const auto& file : files) {
    data::DatasetReader reader(file);
    data::EmbeddingCache cache;
    if (options.embeddings) cache = data::read_embedding_cache(data::embedding_cache_path(file), options.encoder_name);
    // Latents from the cache next to the file when it was made by this autoencoder from this file; else encoded
    // again (and the cache rewritten).
    const std::string latent_path = data::latent_cache_path(file);
    std::optional<data::LatentCache> latents;
    if (autoencoder && options.latent_cache) {
      latents = data::read_latent_cache(latent_path);
      const std::string fp = data::dataset_fingerprint(file);
      if (latents && (latents->autoencoder != ae_fingerprint || latents->dataset != fp)) {
        spdlog::info("{}: was made {}; encoding the frames again", latent_path,
                     latents->autoencoder != ae_fingerprint ? "by another autoencoder" : "from another version of the dataset");
        latents.reset();
      }
      if (!latents) latents = data::LatentCache{ae_fingerprint, fp, {}};
    }
    bool dirty = false;  // the cache gained latents and is rewritten after the file
    int64_t used = 0, from_cache = 0;
    for (int64_t i = 0; i < reader.size(); ++i) {
      if (options.max_demos_per_file > 0 && used >= options.max_demos_per_file) break;
      const std::string& demo = reader.info().demos[static_cast<size_t>(i)];
      const auto hit = latents ? latents->demos.find(demo) : std::map<std::string, at::Tensor>::iterator();
      const bool cached = latents && hit != latents->demos.end();
      data::ReadOptions ro;
      ro.images = autoencoder != nullptr && !cached;
      data::Episode ep = reader.read(i, ro);
      if (options.successful_only && !ep.success) continue;
      TrainingEpisode te;
      te.task = ep.task;
      te.instruction = ep.instruction;
      te.source = file + ":" + demo;
      te.actions = ep.actions.to(at::kFloat);
      te.proprio = at::cat({ep.ee_pos, ep.ee_ori, ep.gripper_states}, 1).to(at::kFloat);
      const int64_t T = te.actions.size(0);
      // Latents of every frame, computed once in batches by the frozen autoencoder.
      if (cached) {
        if (hit->second.size(0) != T)
          throw Error(latent_path + ": " + demo + " has " + std::to_string(hit->second.size(0)) + " latents but " +
                      std::to_string(T) + " frames although the dataset is unchanged; delete the file to rebuild it");
        te.latents = hit->second;
        ++from_cache;
      } else if (autoencoder) {
        const int64_t size = (*autoencoder)->options.image_size();
        std::vector<at::Tensor> parts;
        for (int64_t s = 0; s < T; s += options.encode_batch) {
          const int64_t n = std::min(options.encode_batch, T - s);
          parts.push_back((*autoencoder)->to_latents(frames_for_autoencoder(ep.agentview_rgb.narrow(0, s, n), size)));
        }
        te.latents = at::cat(parts, 0);
        if (latents) {
          latents->demos[demo] = te.latents;
          dirty = true;
        }
      }
      // History embeddings from the cache, which must match the demo frame for frame.
      if (options.embeddings) {
        auto it = cache.demos.find(demo);
        if (it == cache.demos.end())
          throw Error(data::embedding_cache_path(file) + ": no embeddings for " + demo +
                      "; rebuild the cache with `memoryvam embed --data " + file + "`");
        if (it->second.size(0) != T)
          throw Error(data::embedding_cache_path(file) + ": " + demo + " has " + std::to_string(it->second.size(0)) +
                      " embeddings but " + std::to_string(T) + " frames; rebuild it with `memoryvam embed`");
        te.embeddings = it->second;
      }
      data.add(std::move(te));
      ++used;
    }
    if (dirty) {
      try {
        data::write_latent_cache(latent_path, *latents);
      } catch (const std::exception& e) {
        spdlog::warn("{}: could not write the latent cache ({}); the next run encodes the frames again", latent_path,
                     e.what());
      }
    }
    spdlog::info("training data: {} demos from {}{}", used, file,
                 from_cache ? fmt::format(" ({} with latents from its cache)", from_cache) : std::string());
  }
  if (data.episodes_.empty()) throw Error("training data: no (successful) demos in the given files");
  return data;
}

at::Tensor TrainingData::load_frames(const std::vector<std::string>& files, int64_t size, int64_t frame_every,
                                     int64_t max_demos_per_file) {
  if (frame_every < 1) throw Error("load_frames: frame_every must be >= 1");
  std::vector<at::Tensor> parts;
  for (const auto& file : files) {
    data::DatasetReader reader(file);
    const int64_t n = max_demos_per_file > 0 ? std::min(max_demos_per_file, reader.size()) : reader.size();
    for (int64_t i = 0; i < n; ++i) {
      data::Episode ep = reader.read(i);
      at::Tensor idx = at::arange(0, ep.length(), frame_every, at::kLong);
      at::Tensor f = frames_for_autoencoder(ep.agentview_rgb.index_select(0, idx), size);
      // Back to uint8 so a large frame set stays small in memory.
      parts.push_back(f.add(1.0).mul(127.5).round().clamp(0, 255).to(at::kByte).permute({0, 2, 3, 1}).contiguous());
    }
  }
  if (parts.empty()) throw Error("load_frames: no frames in the given datasets");
  return at::cat(parts, 0);
}

TrainingData load_training_data(const core::Config& cfg, const std::vector<std::string>& files,
                                const std::string& autoencoder_path, bool embeddings) {
  backbone::ImageAutoencoder autoencoder(backbone::ImageAutoencoderOptions::from(cfg));
  core::load_module(*autoencoder, autoencoder_path);
  autoencoder->eval();
  TrainingDataOptions options;
  options.embeddings = embeddings;
  options.encoder_name = backbone::make_frame_encoder(cfg)->name();
  return TrainingData::load(files, options, &autoencoder);
}

void require_training_data(const TrainingData& data, bool need_embeddings, const std::string& who) {
  if (data.episodes().empty()) throw Error(who + ": the training data holds no demos");
  for (const auto& e : data.episodes()) {
    if (!e.latents.defined())
      throw Error(who + ": " + e.source + " has no latents; load the data with the autoencoder");
    if (need_embeddings && !e.embeddings.defined())
      throw Error(who + ": " + e.source + " has no history embeddings, which the memory variant needs; load the " +
                  "data with TrainingDataOptions::embeddings (run `memoryvam embed` first)");
  }
}

std::vector<int64_t> TrainingData::lengths() const {
  std::vector<int64_t> out;
  for (const auto& e : episodes_) out.push_back(e.length());
  return out;
}

at::Tensor TrainingData::all_actions() const {
  std::vector<at::Tensor> parts;
  for (const auto& e : episodes_) parts.push_back(e.actions);
  return at::cat(parts, 0);
}

at::Tensor TrainingData::all_proprio() const {
  std::vector<at::Tensor> parts;
  for (const auto& e : episodes_) parts.push_back(e.proprio);
  return at::cat(parts, 0);
}

at::Tensor TrainingData::all_embeddings() const {
  std::vector<at::Tensor> parts;
  for (const auto& e : episodes_) {
    if (!e.embeddings.defined()) throw Error("training data: " + e.source + " was loaded without history embeddings");
    parts.push_back(e.embeddings.reshape({-1, e.embeddings.size(-1)}));
  }
  return at::cat(parts, 0);
}

void set_recap_input_stats(memory::RecapCompressorImpl& recap, const TrainingData& data) {
  if (!recap.options.standardize_input()) return;
  const at::Tensor x = data.all_embeddings().to(torch::kFloat);
  recap.set_input_stats(x.mean(0), x.std(0, /*unbiased=*/false).clamp_min(1e-6));
}

WindowBatch WindowBatch::to(const c10::Device& device) const {
  if (context.defined() && context.device() == device) return *this;
  auto on = [&](const at::Tensor& t) { return t.defined() ? t.to(device) : t; };
  WindowBatch b;
  b.context = on(context);
  b.future = on(future);
  b.future_valid = on(future_valid);
  b.instruction_ids = on(instruction_ids);
  b.history = {on(history.embeddings), on(history.mask), on(history.frame_index)};
  b.complete = on(complete);
  b.step = on(step);
  b.actions = on(actions);
  b.proprio = on(proprio);
  b.ahead_from = on(ahead_from);
  b.ahead_to = on(ahead_to);
  return b;
}

WindowBatch TrainingData::batch(const std::vector<data::Window>& windows, const memory::HistoryOptions& history,
                                int64_t action_horizon, int64_t w_eos, int64_t ahead) const {
  const int64_t B = static_cast<int64_t>(windows.size());
  if (B == 0) throw Error("TrainingData::batch: no windows");
  std::vector<at::Tensor> ctx, fut, fut_valid, hist, acts, prop, from, to;
  std::vector<int64_t> ids, steps, lens;
  for (const auto& w : windows) {
    const TrainingEpisode& e = episodes_.at(static_cast<size_t>(w.episode));
    const int64_t T = e.length();
    // Latent clips: context and future frames gathered by index.
    if (e.latents.defined()) {
      ctx.push_back(e.latents.index_select(0, at::tensor(w.context, at::kLong)));
      fut.push_back(e.latents.index_select(0, at::tensor(w.future, at::kLong)));
    }
    std::vector<uint8_t> valid(w.future_valid.begin(), w.future_valid.end());
    fut_valid.push_back(at::tensor(valid, at::kByte).to(at::kBool));
    // History: frames 0..t of the cached embeddings, slowed down when the window says so (the memory area applies
    // the cap).
    if (e.embeddings.defined())
      hist.push_back(memory::stretch_history(e.embeddings.narrow(0, 0, w.history_length), w.history_stretch));
    // The look-ahead pair: the history's last frame and the frame K steps later, in the episode's own time.
    if (ahead > 0 && e.embeddings.defined()) {
      const int64_t last = w.history_length - 1;
      from.push_back(e.embeddings[last]);
      to.push_back(e.embeddings[std::min(last + ahead, T - 1)]);
    }
    // Action chunk a_t .. a_{t+H_a-1}, the last action repeated past the episode end.
    if (action_horizon > 0) {
      at::Tensor idx = at::arange(w.t, w.t + action_horizon, at::kLong).clamp_max(T - 1);
      acts.push_back(e.actions.index_select(0, idx));
    }
    prop.push_back(e.proprio[w.t]);
    ids.push_back(e.instruction_id);
    steps.push_back(w.t);
    lens.push_back(T);
  }
  WindowBatch b;
  if (!ctx.empty()) {
    b.context = at::stack(ctx);
    b.future = at::stack(fut);
  }
  b.future_valid = at::stack(fut_valid);
  b.instruction_ids = at::tensor(ids, at::kLong);
  b.step = at::tensor(steps, at::kLong);
  b.complete = memory::eos_labels(b.step, at::tensor(lens, at::kLong), w_eos);
  if (!hist.empty()) b.history = memory::pad_histories(hist, history.t_max(), history.overflow());
  if (!acts.empty()) b.actions = at::stack(acts);
  b.proprio = at::stack(prop);
  if (!from.empty()) {
    b.ahead_from = at::stack(from);
    b.ahead_to = at::stack(to);
  }
  return b;
}

}  // namespace mvam::train
