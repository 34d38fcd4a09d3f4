#include "memoryvam/backbone/video_backbone.h"

#include <ATen/CPUGeneratorImpl.h>

#include <torch/torch.h>

#include "memoryvam/backbone/image_autoencoder.h"
#include "memoryvam/backbone/video_dit.h"
#include "memoryvam/backbone/video_unet.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::backbone {

at::Tensor VideoBackbone::feature_noise(int64_t batch, uint64_t seed) const {
  const VideoShape s = video_shape();
  auto gen = at::detail::createCPUGenerator(seed);
  return torch::randn({batch, s.future_frames, s.channels, s.height, s.width}, gen, torch::kFloat);
}

BackboneFeatures VideoBackbone::features(const at::Tensor& context, const VideoConditioning& cond,
                                         std::optional<double> level, uint64_t seed) {
  return features_from_noise(context, cond, feature_noise(context.size(0), seed).to(context.device()), level);
}

at::Tensor VideoBackbone::rollout(const at::Tensor& context, const VideoConditioning& cond, int64_t num_chunks,
                                  const SampleOptions& options) {
  if (num_chunks < 1) throw Error("rollout: num_chunks must be at least 1, got " + std::to_string(num_chunks));
  const int64_t r = video_shape().context_frames;
  at::Tensor ctx = context;
  std::vector<at::Tensor> chunks;
  for (int64_t i = 0; i < num_chunks; ++i) {
    SampleOptions o = options;
    o.seed = options.seed + static_cast<uint64_t>(i);
    chunks.push_back(sample(ctx, cond, o));
    // The newest r frames (old context + this chunk) become the next context.
    const at::Tensor all = torch::cat({ctx, chunks.back()}, 1);
    ctx = all.narrow(1, all.size(1) - r, r).contiguous();
  }
  return torch::cat(chunks, 1);
}

namespace {
bool variant_uses_backbone_memory(const core::Config& cfg) {
  const std::string v = cfg.get_or<std::string>("run.variant", "full");
  if (v != "none" && v != "pathway1" && v != "pathway2" && v != "full")
    throw Error("run.variant must be \"none\", \"pathway1\", \"pathway2\" or \"full\", got \"" + v + "\"");
  return v == "pathway1" || v == "full";
}

int64_t autoencoder_parameter_count(const ImageAutoencoderOptions& o) {
  const auto& mult = o.channel_mult();
  const int64_t levels = static_cast<int64_t>(mult.size()), c0 = o.base_channels(), C = o.latent_channels();
  const int64_t c_last = c0 * mult.back();
  auto conv3 = [](int64_t i, int64_t n) { return i * n * 9 + n; };
  auto res = [](int64_t i, int64_t n) { return res_block_parameter_count(ResBlockOptions(i, n)); };
  int64_t total = conv3(3, c0) + res(c_last, c_last) + 2 * c_last + conv3(c_last, 2 * C);
  int64_t ch = c0;
  for (int64_t i = 0; i < levels; ++i) {
    for (int64_t j = 0; j < o.num_res_blocks(); ++j, ch = c0 * mult[i]) total += res(ch, c0 * mult[i]);
    if (i + 1 < levels) total += conv3(ch, ch);
  }
  total += conv3(C, c_last) + res(c_last, c_last) + 2 * c0 + conv3(c0, 3);
  ch = c_last;
  for (int64_t i = levels - 1; i >= 0; --i) {
    for (int64_t j = 0; j < o.num_res_blocks(); ++j, ch = c0 * mult[i]) total += res(ch, c0 * mult[i]);
    if (i > 0) total += conv3(ch, ch);
  }
  return total;
}
}  // namespace

std::shared_ptr<VideoBackbone> make_video_backbone(const core::Config& cfg, std::optional<bool> with_memory) {
  const bool mem = with_memory.value_or(variant_uses_backbone_memory(cfg));
  const std::string kind = cfg.get_or<std::string>("run.backbone", "unet");
  if (kind == "unet") return VideoUNet(VideoUNetOptions::from(cfg, mem)).ptr();
  if (kind == "dit") return VideoDiT(VideoDiTOptions::from(cfg, mem)).ptr();
  throw Error("run.backbone must be \"unet\" or \"dit\", got \"" + kind + "\"");
}

std::vector<std::pair<std::string, int64_t>> parameter_counts(const core::Config& cfg) {
  std::vector<std::pair<std::string, int64_t>> out;
  out.emplace_back("backbone.autoencoder", autoencoder_parameter_count(ImageAutoencoderOptions::from(cfg)));
  const auto unet = unet_parameter_count(VideoUNetOptions::from(cfg, true));
  const auto dit = dit_parameter_count(VideoDiTOptions::from(cfg, true));
  out.emplace_back("backbone.unet", unet.first - unet.second);
  out.emplace_back("backbone.unet.memory", unet.second);
  out.emplace_back("backbone.dit", dit.first - dit.second);
  out.emplace_back("backbone.dit.memory", dit.second);
  return out;
}

}  // namespace mvam::backbone
