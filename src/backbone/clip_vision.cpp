#include "memoryvam/backbone/clip_vision.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::backbone {

void ClipVisionOptions::validate() const {
  if (image_size() <= 0 || patch_size() <= 0 || width() <= 0 || num_layers() <= 0 || num_heads() <= 0 ||
      embed_dim() <= 0 || mlp_width() < 0)
    throw Error("ClipVisionOptions: every size must be positive");
  if (image_size() % patch_size())
    throw Error("CLIP vision: image_size " + std::to_string(image_size()) + " is not a multiple of patch_size " +
                std::to_string(patch_size()));
}

int64_t ClipVisionOptions::num_tokens() const {
  const int64_t g = image_size() / patch_size();
  return g * g + 1;
}

ClipVisionImpl::ClipVisionImpl(const ClipVisionOptions& options_) : options(options_) { reset(); }

void ClipVisionImpl::reset() {
  options.validate();
  const int64_t w = options.width(), p = options.patch_size();
  // OpenAI's initialisation (scale W^-½); published weights replace it (clip_weights.h).
  const double scale = 1.0 / std::sqrt(static_cast<double>(w));
  patch_embedding = register_parameter("patch_embedding", torch::randn({w, 3, p, p}) * scale);
  class_embedding = register_parameter("class_embedding", torch::randn({w}) * scale);
  positional_embedding = register_parameter("positional_embedding", torch::randn({options.num_tokens(), w}) * scale);
  ln_pre = register_module("ln_pre", torch::nn::LayerNorm(torch::nn::LayerNormOptions({w}).eps(1e-5)));
  transformer = register_module(
      "transformer",
      ClipTransformer(ClipTransformerOptions(w, options.num_layers(), options.num_heads()).mlp_width(options.mlp_width())));
  ln_post = register_module("ln_post", torch::nn::LayerNorm(torch::nn::LayerNormOptions({w}).eps(1e-5)));
  projection = register_parameter("projection", torch::randn({options.embed_dim(), w}) * scale);
}

at::Tensor ClipVisionImpl::forward(const at::Tensor& pixels) {
  const int64_t s = options.image_size();
  check_shape(pixels, {-1, 3, s, s}, "CLIP vision pixels");
  const int64_t b = pixels.size(0), w = options.width();
  // Patches → [B, N, W], class token first, then positions.
  at::Tensor x = torch::conv2d(pixels, patch_embedding, {}, options.patch_size()).flatten(2).transpose(1, 2);
  x = torch::cat({class_embedding.view({1, 1, w}).expand({b, 1, w}), x}, 1) + positional_embedding;
  x = transformer(ln_pre(x));
  return torch::matmul(ln_post(x.select(1, 0)), projection.t());
}

}  // namespace mvam::backbone
