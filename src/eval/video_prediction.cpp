#include "memoryvam/eval/video_prediction.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/device.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/progress.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/eval/eval_config.h"
#include "memoryvam/eval/gate_replay.h"
#include "memoryvam/eval/generated_stop_ratio.h"
#include "memoryvam/eval/stop_ratio_table.h"
#include "memoryvam/metrics/fvd.h"
#include "memoryvam/metrics/image_metrics.h"
#include "memoryvam/metrics/lpips.h"
#include "memoryvam/memory/history_cache.h"
#include "memoryvam/sim/task.h"
#include "memoryvam/train/training_data.h"

namespace mvam::eval {

namespace fs = std::filesystem;

void VideoPredictionOptions::validate() const {
  core::parse_device(device_, "--device");
  if (chunks_.empty()) throw Error("video prediction: give at least one rollout length (chunks)");
  for (int64_t c : chunks_)
    if (c < 1) throw Error("video prediction: rollout lengths must be >= 1 chunk, got " + std::to_string(c));
  if (windows_per_demo_ < 1) throw Error("video prediction: windows_per_demo must be >= 1");
  if (batch_size_ < 1) throw Error("video prediction: batch_size must be >= 1");
  if (num_steps_ < 0) throw Error("video prediction: num_steps must be >= 0");
  if (fvd_size_ < 0) throw Error("video prediction: fvd_size must be >= 0 (0 = frames as decoded)");
}

namespace {
c10::Device device_of(torch::nn::Module& module) {
  const auto p = module.parameters();
  return p.empty() ? c10::Device(c10::kCPU) : p.front().device();
}
}  // namespace

at::Tensor decode_latents(train::Stage1ModelImpl& model, const at::Tensor& z) {
  return model.autoencoder->from_latents(z.to(device_of(*model.autoencoder))).to(at::kCPU);
}

std::vector<HeldOutDemo> encode_heldout(const std::vector<std::string>& files, backbone::ImageAutoencoder& autoencoder,
                                        const backbone::FrameEncoder& encoder) {
  torch::NoGradGuard no_grad;
  autoencoder->eval();
  const c10::Device device = device_of(*autoencoder);
  // A task outside the registry has no known goal length, so its demos have no t*.
  const std::vector<std::string> registered = sim::task_names();
  std::vector<HeldOutDemo> demos;
  for (const auto& file : train::expand_dataset_paths(files)) {
    data::DatasetReader reader(file);
    for (int64_t i = 0; i < reader.size(); ++i) {
      const data::Episode ep = reader.read(i);
      HeldOutDemo d;
      d.task = ep.task;
      d.instruction = ep.instruction;
      if (std::find(registered.begin(), registered.end(), ep.task) != registered.end())
        d.completion_step = demo_completion_step(ep);
      const int64_t T = ep.length();
      d.frames = train::frames_for_autoencoder(ep.agentview_rgb, autoencoder->options.image_size());
      std::vector<at::Tensor> z;
      for (int64_t s = 0; s < T; s += 32)
        z.push_back(autoencoder->to_latents(d.frames.narrow(0, s, std::min<int64_t>(32, T - s)).to(device)).to(at::kCPU));
      d.latents = at::cat(z, 0);
      d.embeddings = encoder.encode(ep.agentview_rgb).to(at::kCPU, at::kFloat);
      demos.push_back(std::move(d));
    }
  }
  return demos;
}

at::Tensor predict_clips(train::Stage1ModelImpl& model, const at::Tensor& context,
                         const std::vector<std::string>& instructions, const std::vector<at::Tensor>& histories,
                         int64_t chunks, int64_t num_steps, uint64_t seed) {
  const c10::Device device = device_of(model);
  const backbone::TextEncoding text = model.text_encoder->encode(instructions).to(device);
  backbone::VideoConditioning cond{text.tokens, text.mask, {}, {}};
  if (model.memory_config.in_backbone()) {
    std::vector<at::Tensor> on_device;
    for (const auto& h : histories) on_device.push_back(h.to(device));
    const memory::RecapOutput G =
        model.recap(memory::training_history(on_device, model.memory_config.history, /*training=*/false));
    cond.memory = G.tokens;
    cond.memory_mask = G.mask;
  }
  backbone::SampleOptions so;
  so.num_steps = num_steps;
  so.seed = seed;
  return model.backbone->rollout(context.to(device), cond, chunks, so).to(at::kCPU);
}

PredictionClips prediction_clips(const std::vector<HeldOutDemo>& demos, const backbone::VideoShape& shape,
                                 const VideoPredictionOptions& options) {
  options.validate();
  const int64_t r = shape.context_frames;
  const int64_t L = *std::max_element(options.chunks().begin(), options.chunks().end()) * shape.future_frames;
  PredictionClips clips;
  std::vector<at::Tensor> ctx, fut_z, fut_x;
  int64_t too_short = 0;
  for (const auto& d : demos) {
    // Start steps t with r context frames up to t and L true frames after it.
    const int64_t first = r - 1, last = d.length() - 1 - L;
    if (last < first) {
      ++too_short;
      continue;
    }
    const int64_t n = options.windows_per_demo();
    for (int64_t k = 0; k < n; ++k) {
      // Evenly spread, both ends included when there are two or more windows.
      const int64_t t = n == 1 ? (first + last) / 2 : first + (last - first) * k / (n - 1);
      ctx.push_back(d.latents.narrow(0, t - r + 1, r));
      fut_z.push_back(d.latents.narrow(0, t + 1, L));
      fut_x.push_back(d.frames.narrow(0, t + 1, L).add(1.0).div(2.0));
      clips.histories.push_back(d.embeddings.narrow(0, 0, t + 1).contiguous());
      clips.tasks.push_back(d.task);
      clips.instructions.push_back(d.instruction);
    }
  }
  if (ctx.empty())
    throw Error(fmt::format("video prediction: none of the {} demo(s) has the {} + {} frames a {}-frame rollout needs; "
                            "use shorter rollouts (fewer chunks)", too_short, r, L, L));
  // Short demos (e.g. bowl_plate's ~28 steps against an 8-chunk rollout) are left out; say so.
  if (too_short > 0)
    spdlog::warn("video prediction: {} demo(s) shorter than the {} + {} frames a {}-frame rollout needs were skipped",
                 too_short, r, L, L);
  clips.context = at::stack(ctx);
  clips.future_latents = at::stack(fut_z);
  clips.future_frames = at::stack(fut_x);
  return clips;
}

namespace {

// Features [B, D] of videos [B, n, 3, S, S] in [0, 1], resized to options.fvd_size() first.
at::Tensor fvd_features(metrics::VideoFeatureExtractor& net, const at::Tensor& videos,
                        const VideoPredictionOptions& options) {
  at::Tensor v = videos;
  const int64_t size = options.fvd_size();
  if (size > 0 && (v.size(3) != size || v.size(4) != size)) {
    namespace F = torch::nn::functional;
    const at::Tensor frames = F::interpolate(
        v.flatten(0, 1), F::InterpolateFuncOptions().size(std::vector<int64_t>{size, size}).mode(torch::kBilinear).align_corners(false));
    v = frames.view({videos.size(0), videos.size(1), 3, size, size});
  }
  try {
    return net.features(v);
  } catch (const c10::Error& e) {
    throw Error(fmt::format("FVD: the network {} failed on videos [{}, {}, 3, {}, {}] ({}); I3D needs ≥ 9 frames "
                            "(--chunks with longer rollouts only) at 224 × 224 (--fvd-size)",
                            options.fvd_network(), v.size(0), v.size(1), v.size(3), v.size(4),
                            e.what_without_backtrace()));
  }
}

}  // namespace

VideoPredictionResult evaluate_video_prediction(train::Stage1ModelImpl& model, const PredictionClips& clips,
                                                const VideoPredictionOptions& options) {
  options.validate();
  torch::NoGradGuard no_grad;
  model.eval();
  const backbone::VideoShape vs = model.backbone->video_shape();
  const int64_t N = clips.size(), H = vs.future_frames;
  const int64_t max_chunks = *std::max_element(options.chunks().begin(), options.chunks().end());
  if (clips.future_latents.size(1) < max_chunks * H)
    throw Error("video prediction: the clips hold " + std::to_string(clips.future_latents.size(1)) +
                " future frames but the longest rollout needs " + std::to_string(max_chunks * H));
  check_shape(clips.context, {N, vs.context_frames, vs.channels, vs.height, vs.width}, "clips.context [N, r, C, h, w]");
  const bool with_memory = model.memory_config.in_backbone();
  // The perceptual networks, when their weights were given.
  metrics::Lpips lpips{nullptr};
  if (!options.lpips_weights().empty()) lpips = metrics::load_lpips(options.lpips_weights());
  std::unique_ptr<metrics::TorchScriptVideoFeatures> fvd_net;
  if (!options.fvd_network().empty()) fvd_net = std::make_unique<metrics::TorchScriptVideoFeatures>(options.fvd_network());

  std::map<int64_t, std::vector<at::Tensor>> mse, ssim_v, psnr_v, lpips_v, fvd_real, fvd_fake;
  core::Progress bar("video prediction", N, "clip");
  for (int64_t s = 0; s < N; s += options.batch_size()) {
    const int64_t B = std::min(options.batch_size(), N - s);
    const std::vector<std::string> instr(clips.instructions.begin() + s, clips.instructions.begin() + s + B);
    const std::vector<at::Tensor> hist(clips.histories.begin() + s, clips.histories.begin() + s + B);
    // The same noise for every model: the seed depends on the batch only.
    const at::Tensor pred = predict_clips(model, clips.context.narrow(0, s, B), instr, hist, max_chunks,
                                          options.num_steps(), options.seed() + static_cast<uint64_t>(s));  // [B, L_pred, C, h, w]
    // FVD reads every predicted frame: decode the whole rollout once, [B, L_pred, 3, S, S] in [0, 1].
    at::Tensor video;
    if (fvd_net) {
      const at::Tensor rgb = decode_latents(model, pred.flatten(0, 1)).add(1.0).div(2.0).clamp(0.0, 1.0);
      video = rgb.view({B, pred.size(1), rgb.size(1), rgb.size(2), rgb.size(3)});
    }
    const at::Tensor true_z = clips.future_latents.narrow(0, s, B);
    for (int64_t c : options.chunks()) {
      const int64_t n = c * H;
      mse[c].push_back((pred.narrow(1, 0, n) - true_z.narrow(1, 0, n)).pow(2).mean({1, 2, 3, 4}));
      // Last predicted frame, decoded, vs the true frame.
      const at::Tensor rgb = decode_latents(model, pred.select(1, n - 1)).add(1.0).div(2.0).clamp(0.0, 1.0);
      const at::Tensor truth = clips.future_frames.narrow(0, s, B).select(1, n - 1);
      ssim_v[c].push_back(metrics::ssim(rgb, truth));
      psnr_v[c].push_back(metrics::psnr(rgb, truth));
      if (lpips) lpips_v[c].push_back(lpips->forward(rgb, truth));
      if (fvd_net) {
        fvd_fake[c].push_back(fvd_features(*fvd_net, video.narrow(1, 0, n), options));
        fvd_real[c].push_back(fvd_features(*fvd_net, clips.future_frames.narrow(0, s, B).narrow(1, 0, n), options));
      }
    }
    bar.update(B);
  }
  bar.finish();
  // Per-clip scores [N_clip] for every rollout length.
  std::map<int64_t, at::Tensor> mse_all, ssim_all, psnr_all, lpips_all;
  for (int64_t c : options.chunks()) {
    mse_all[c] = at::cat(mse[c]).to(at::kDouble);
    ssim_all[c] = at::cat(ssim_v[c]).to(at::kDouble);
    psnr_all[c] = at::cat(psnr_v[c]).to(at::kDouble);
    if (lpips) lpips_all[c] = at::cat(lpips_v[c]).to(at::kDouble);
  }

  // Means per task and over all clips.
  VideoPredictionResult result;
  result.memory = with_memory;
  std::vector<std::string> tasks = clips.tasks;
  std::sort(tasks.begin(), tasks.end());
  tasks.erase(std::unique(tasks.begin(), tasks.end()), tasks.end());
  tasks.push_back("all");
  for (const auto& task : tasks) {
    std::vector<int64_t> idx;
    for (int64_t i = 0; i < N; ++i)
      if (task == "all" || clips.tasks[static_cast<size_t>(i)] == task) idx.push_back(i);
    const at::Tensor sel = at::tensor(idx, at::kLong);
    auto mean_of = [&](const at::Tensor& scores) { return scores.index_select(0, sel).mean().item<double>(); };
    for (int64_t c : options.chunks()) {
      VideoPredictionRow row;
      row.task = task;
      row.chunks = c;
      row.frames = c * H;
      row.clips = static_cast<int64_t>(idx.size());
      row.latent_mse = mean_of(mse_all[c]);
      row.ssim = mean_of(ssim_all[c]);
      row.psnr = mean_of(psnr_all[c]);
      if (lpips) row.lpips = mean_of(lpips_all[c]);
      // A Fréchet distance needs two videos or more.
      if (fvd_net && task == "all" && N >= 2)
        row.fvd = metrics::frechet_distance(at::cat(fvd_real[c]), at::cat(fvd_fake[c]));
      result.rows.push_back(row);
    }
  }
  return result;
}

Table video_prediction_table(const std::vector<std::pair<std::string, VideoPredictionResult>>& results) {
  if (results.empty()) throw Error("video_prediction_table: no results");
  std::vector<int64_t> frames;
  for (const auto& row : results.front().second.rows)
    if (std::find(frames.begin(), frames.end(), row.frames) == frames.end()) frames.push_back(row.frames);
  // LPIPS and FVD columns only when some model was scored with them.
  auto measured = [&](double VideoPredictionRow::*field) {
    for (const auto& [label, r] : results)
      for (const auto& row : r.rows)
        if (!std::isnan(row.*field)) return true;
    return false;
  };
  const bool has_lpips = measured(&VideoPredictionRow::lpips), has_fvd = measured(&VideoPredictionRow::fvd);
  std::vector<std::string> metric_names{"MSE", "SSIM", "PSNR"};
  if (has_lpips) metric_names.push_back("LPIPS");
  if (has_fvd) metric_names.push_back("FVD");
  Table t;
  t.title = "Held-out video prediction: latent MSE, last-frame SSIM and PSNR (dB) per rollout length";
  t.columns = {"model", "memory", "task", "clips"};
  for (int64_t f : frames)
    for (const auto& m : metric_names) t.columns.push_back(fmt::format("{} @{}", m, f));
  for (const auto& [label, r] : results) {
    std::vector<std::string> tasks;
    for (const auto& row : r.rows)
      if (std::find(tasks.begin(), tasks.end(), row.task) == tasks.end()) tasks.push_back(row.task);
    for (const auto& task : tasks) {
      std::vector<Cell> cells{Cell::text(label), Cell::text(r.memory ? "yes" : "no"), Cell::text(task)};
      bool counted = false;
      for (int64_t f : frames) {
        auto it = std::find_if(r.rows.begin(), r.rows.end(),
                               [&](const VideoPredictionRow& row) { return row.task == task && row.frames == f; });
        if (it == r.rows.end()) throw Error("video_prediction_table: " + label + " lacks " + task + " @" + std::to_string(f));
        if (!counted) {
          cells.push_back(Cell::integer(it->clips));
          counted = true;
        }
        cells.push_back(Cell::number(it->latent_mse, 4));
        cells.push_back(Cell::number(it->ssim, 3));
        cells.push_back(Cell::number(it->psnr, 2));
        if (has_lpips) cells.push_back(std::isnan(it->lpips) ? Cell::missing() : Cell::number(it->lpips, 4));
        if (has_fvd) cells.push_back(std::isnan(it->fvd) ? Cell::missing() : Cell::number(it->fvd, 2));
      }
      t.rows.push_back(std::move(cells));
    }
  }
  t.notes.push_back("rollouts of n·H_v frames are iterative (each chunk fed back as context); the memory stays the "
                    "one built from the history up to the window's last context frame");
  t.notes.push_back("MSE over all predicted latent frames up to that length; SSIM / PSNR" +
                    std::string(has_lpips ? " / LPIPS" : "") + " of the last predicted frame, decoded, against the real frame");
  t.notes.push_back(has_lpips ? "LPIPS: AlexNet LPIPS (metrics/lpips.h)"
                              : "LPIPS skipped: no LPIPS weights given (eval-video --lpips-weights F)");
  t.notes.push_back(has_fvd ? "FVD: Fréchet distance of the feature network's features of all predicted vs real videos "
                              "up to that length, on the \"all\" rows (— per task)"
                            : "FVD skipped: no video feature network given (eval-video --fvd-network F)");
  t.validate();
  return t;
}

namespace {

bool same_state(const std::map<std::string, at::Tensor>& a, const std::map<std::string, at::Tensor>& b) {
  if (a.size() != b.size()) return false;
  for (const auto& [k, v] : a) {
    auto it = b.find(k);
    if (it == b.end() || !v.sizes().equals(it->second.sizes()) || !torch::equal(v, it->second)) return false;
  }
  return true;
}

}  // namespace

VideoEvaluation compare_video_prediction(const std::vector<std::string>& checkpoints,
                                         const std::vector<std::string>& files, const VideoPredictionOptions& options) {
  if (checkpoints.empty()) throw Error("eval-video: give at least one Stage 1 checkpoint (--checkpoint)");
  std::vector<std::pair<std::string, VideoPredictionResult>> results;
  std::vector<std::pair<std::string, std::vector<metrics::StopRatioResult>>> stops;
  metrics::StopRatioOptions stop_options;
  PredictionClips clips;
  StopClips completed;  // the completed demos, for Table 3c
  backbone::VideoShape shape0;
  std::map<std::string, at::Tensor> autoencoder0;
  for (size_t i = 0; i < checkpoints.size(); ++i) {
    const std::string& path = checkpoints[i];
    const core::CheckpointInfo info = core::read_checkpoint_info(path);
    const core::Config cfg = core::Config::from_string(info.config_toml, path);
    train::Stage1Model model(cfg);
    core::load_checkpoint(path, *model, nullptr, /*restore_rng=*/false);
    model->to(core::parse_device(options.device(), "--device"));
    const backbone::VideoShape vs = model->backbone->video_shape();
    const auto autoencoder = core::module_state(*model->autoencoder);
    if (i == 0) {
      shape0 = vs;
      autoencoder0 = autoencoder;
      const std::vector<HeldOutDemo> demos = encode_heldout(files, model->autoencoder, *backbone::make_frame_encoder(cfg));
      clips = prediction_clips(demos, vs, options);
      if (options.stop_ratio()) {
        stop_options = EvalOptions::from(cfg).stop_ratio;
        completed = stop_clips(demos, vs, metrics::stop_windows(stop_options));
        if (completed.size() == 0)
          spdlog::warn("eval-video: no held-out demo completed its task; the stop ratio on generated video is skipped");
      }
    } else if (vs.context_frames != shape0.context_frames || vs.future_frames != shape0.future_frames ||
               vs.channels != shape0.channels || vs.height != shape0.height || vs.width != shape0.width) {
      throw Error(path + ": its clip geometry (r, H_v, latent shape) differs from " + checkpoints[0] +
                  "'s; compare checkpoints of the same preset");
    } else if (!same_state(autoencoder, autoencoder0)) {
      // The clips' latents come from the first checkpoint's autoencoder; another one reads them differently.
      throw Error(path + ": its autoencoder differs from " + checkpoints[0] +
                  "'s; compare Stage 1 checkpoints trained on the same frozen autoencoder");
    }
    // "<variant> <run>/<phase> @<step>": a memory phase's steps come on top of its memoryless warm start.
    const fs::path run = fs::path(path).parent_path().parent_path();
    const std::string label = fmt::format("{} {}/{} @{}", cfg.get_or<std::string>("run.variant", "?"),
                                          run.parent_path().filename().string(), run.filename().string(), info.step);
    results.emplace_back(label, evaluate_video_prediction(*model, clips, options));
    if (completed.size() > 0)
      stops.emplace_back(label, generated_stop_ratios(*model, completed, stop_options, options).ratios);
  }
  VideoEvaluation out{video_prediction_table(results), std::nullopt};
  if (!stops.empty()) {
    Table t = stop_ratio_table(stops, stop_options, kGeneratedStopRatioTitle);
    t.notes.push_back(fmt::format("{} completed held-out demos; each row's videos are the model's rollouts from the "
                                  "real frames ending at max(r − 1, t* − w_pre) and at t* (eval/generated_stop_ratio.h)",
                                  completed.size()));
    out.stop_ratio = std::move(t);
  }
  return out;
}

}  // namespace mvam::eval
