#include "memoryvam/backbone/clip_encoders.h"

#include <cmath>
#include <cstdio>
#include <filesystem>

#include <torch/torch.h>

#include "memoryvam/backbone/clip_weights.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::backbone {
namespace {

// FNV-1a over a tensor's float32 bytes: a short, stable identity of the weights for cache names.
uint64_t fingerprint(const at::Tensor& t, uint64_t h = 1469598103934665603ULL) {
  const at::Tensor c = t.to(torch::kFloat).contiguous();
  const auto* p = static_cast<const unsigned char*>(c.data_ptr());
  for (size_t i = 0; i < static_cast<size_t>(c.numel()) * sizeof(float); ++i) {
    h ^= p[i];
    h *= 1099511628211ULL;
  }
  return h;
}

std::string hex(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

std::string require_file(const std::string& path, const std::string& key) {
  if (path.empty()) throw Error(key + " is not set; give the CLIP safetensors file (docs/backbone.md says how to get it)");
  if (!std::filesystem::is_regular_file(path)) throw Error(key + " = \"" + path + "\": no such file");
  return path;
}

}  // namespace

std::vector<std::string> clip_setting_problems(const core::Config& cfg) {
  std::vector<std::string> problems;
  auto check = [&](const std::string& key, bool required, const std::string& what) {
    const std::string path = cfg.get_or<std::string>(key, "");
    if (path.empty() && required)
      problems.push_back(key + " is not set: " + what + " (docs/backbone.md says how to get it)");
    else if (!path.empty() && !std::filesystem::is_regular_file(path))
      problems.push_back(key + " = \"" + path + "\": no such file");
  };
  if (cfg.get_or<std::string>("frame_encoder.kind", "") == "clip")
    check("frame_encoder.weights", true, "the CLIP safetensors file for frame_encoder.kind = \"clip\"");
  if (cfg.get_or<std::string>("text_encoder.kind", "") == "clip") {
    check("text_encoder.weights", true, "the CLIP safetensors file for text_encoder.kind = \"clip\"");
    check("text_encoder.vocab", false, "");
    check("text_encoder.merges", true, "CLIP's merges.txt or bpe_simple_vocab_16e6.txt.gz");
  }
  return problems;
}

at::Tensor clip_preprocess(const at::Tensor& frames, int64_t size) {
  check_dim(frames, 4, "CLIP frames");
  // To float [B, 3, H, W] in 0..255.
  at::Tensor x;
  if (frames.scalar_type() == torch::kByte) {
    const bool channels_first = frames.size(1) == 3 && frames.size(3) != 3;
    x = (channels_first ? frames : frames.permute({0, 3, 1, 2})).to(torch::kFloat);
  } else {
    check_shape(frames, {-1, 3, -1, -1}, "CLIP frames (float, [-1, 1])");
    x = (frames.to(torch::kFloat) + 1.0) * 127.5;
  }
  check_shape(x, {-1, 3, -1, -1}, "CLIP frames");
  x = x.to(torch::kCPU);
  const int64_t h = x.size(2), w = x.size(3);
  // Shortest side → size, the other side truncated as torchvision's Resize(int) computes it.
  const int64_t nh = h <= w ? size : static_cast<int64_t>(static_cast<double>(size) * h / w);
  const int64_t nw = h <= w ? static_cast<int64_t>(static_cast<double>(size) * w / h) : size;
  // PIL resizes 8-bit images one axis at a time, width first, rounding to 8 bits after each pass; so does this.
  namespace F = torch::nn::functional;
  auto resize = [](const at::Tensor& t, int64_t th, int64_t tw) {
    return F::interpolate(t, F::InterpolateFuncOptions()
                                 .size(std::vector<int64_t>{th, tw})
                                 .mode(torch::kBicubic)
                                 .align_corners(false)
                                 .antialias(true))
        .round()
        .clamp(0.0, 255.0);
  };
  if (nw != w) x = resize(x, h, nw);
  if (nh != h) x = resize(x, nh, nw);
  // Centre crop, offsets rounded half to even as Python's round() does.
  const auto top = static_cast<int64_t>(std::nearbyint((nh - size) / 2.0));
  const auto left = static_cast<int64_t>(std::nearbyint((nw - size) / 2.0));
  x = x.narrow(2, top, size).narrow(3, left, size) / 255.0;
  const at::Tensor mean = torch::tensor({0.48145466f, 0.4578275f, 0.40821073f}).view({1, 3, 1, 1});
  const at::Tensor std = torch::tensor({0.26862954f, 0.26130258f, 0.27577711f}).view({1, 3, 1, 1});
  return ((x - mean) / std).contiguous();
}

ClipFrameEncoder::ClipFrameEncoder(const ClipFrameEncoderOptions& options) : options_(options) {
  const ClipWeights w = read_clip_weights(require_file(options_.weights, "frame_encoder.weights"));
  model_ = ClipVision(clip_vision_options(w, options_.num_heads));
  load_clip_vision(*model_, w);
  model_->eval();
  const auto& o = model_->options;
  name_ = "clip:" + std::filesystem::path(options_.weights).filename().string() + ":" +
          hex(fingerprint(model_->projection, fingerprint(model_->class_embedding))) + ":vit" +
          std::to_string(o.width()) + "x" + std::to_string(o.num_layers()) + "/" + std::to_string(o.patch_size()) +
          "@" + std::to_string(o.image_size()) + ":dim=" + std::to_string(o.embed_dim()) +
          (options_.normalize ? ":normalized" : "");
}

at::Tensor ClipFrameEncoder::encode(const at::Tensor& frames) const {
  torch::NoGradGuard no_grad;
  // The PIL-exact resize runs on the CPU; the tower on its own device.
  at::Tensor e = model_.ptr()->forward(clip_preprocess(frames, model_->options.image_size()).to(device()));
  if (options_.normalize) e = e / e.norm(2, 1, /*keepdim=*/true).clamp_min(1e-12);
  return e;
}

ClipTextEncoder::ClipTextEncoder(const ClipTextEncoderOptions& options)
    : options_(options), tokenizer_(ClipTokenizer::from_files(options.vocab, options.merges)) {
  const ClipWeights w = read_clip_weights(require_file(options_.weights, "text_encoder.weights"));
  model_ = ClipText(clip_text_options(w, options_.num_heads));
  load_clip_text(*model_, w);
  model_->eval();
  if (tokenizer_.vocab_size() > model_->options.vocab_size())
    throw Error("text_encoder: the tokenizer has " + std::to_string(tokenizer_.vocab_size()) + " tokens but " +
                options_.weights + " embeds " + std::to_string(model_->options.vocab_size()) +
                "; vocab/merges and weights must come from the same CLIP");
  const auto& o = model_->options;
  name_ = "clip_text:" + std::filesystem::path(options_.weights).filename().string() + ":" +
          hex(fingerprint(model_->projection)) + ":w" + std::to_string(o.width()) + "x" +
          std::to_string(o.num_layers()) + ":dim=" + std::to_string(o.embed_dim());
}

TextEncoding ClipTextEncoder::encode(const std::vector<std::string>& texts) const {
  torch::NoGradGuard no_grad;
  const int64_t b = static_cast<int64_t>(texts.size()), l = max_length();
  at::Tensor ids = torch::empty({b, l}, torch::kLong);
  for (int64_t i = 0; i < b; ++i) {
    const auto row = tokenizer_.tokenize(texts[static_cast<size_t>(i)], l);
    ids[i].copy_(torch::tensor(row, torch::kLong));
  }
  const ClipTextOutput out = model_.ptr()->forward(ids);
  // Positions up to and including end-of-text are the instruction (the causal tower never looks past them).
  const at::Tensor mask = torch::arange(l).unsqueeze(0) <= ids.argmax(1).unsqueeze(1);  // [B, L]
  return {out.tokens * mask.unsqueeze(-1), mask, out.pooled};
}

}  // namespace mvam::backbone
