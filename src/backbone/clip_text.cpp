#include "memoryvam/backbone/clip_text.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::backbone {

void ClipTextOptions::validate() const {
  if (vocab_size() <= 0 || context_length() <= 0 || width() <= 0 || num_layers() <= 0 || num_heads() <= 0 ||
      embed_dim() <= 0 || mlp_width() < 0)
    throw Error("ClipTextOptions: every size must be positive");
}

ClipTextImpl::ClipTextImpl(const ClipTextOptions& options_) : options(options_) { reset(); }

void ClipTextImpl::reset() {
  options.validate();
  const int64_t w = options.width();
  // OpenAI's initialisation; published weights replace it (clip_weights.h).
  token_embedding = register_parameter("token_embedding", torch::randn({options.vocab_size(), w}) * 0.02);
  positional_embedding = register_parameter("positional_embedding", torch::randn({options.context_length(), w}) * 0.01);
  transformer = register_module("transformer", ClipTransformer(ClipTransformerOptions(w, options.num_layers(),
                                                                                      options.num_heads())
                                                                   .mlp_width(options.mlp_width())
                                                                   .causal(true)));
  ln_final = register_module("ln_final", torch::nn::LayerNorm(torch::nn::LayerNormOptions({w}).eps(1e-5)));
  projection = register_parameter("projection", torch::randn({options.embed_dim(), w}) / std::sqrt(static_cast<double>(w)));
}

ClipTextOutput ClipTextImpl::forward(const at::Tensor& ids) {
  check_dim(ids, 2, "CLIP text ids");
  const int64_t b = ids.size(0), l = ids.size(1);
  if (ids.scalar_type() != torch::kLong) throw Error("CLIP text ids must be int64, got " + std::string(c10::toString(ids.scalar_type())));
  if (l < 1 || l > options.context_length())
    throw Error("CLIP text ids: length " + std::to_string(l) + " must be in 1.." + std::to_string(options.context_length()));
  if (ids.min().item<int64_t>() < 0 || ids.max().item<int64_t>() >= options.vocab_size())
    throw Error("CLIP text ids: a token id is outside the vocabulary of " + std::to_string(options.vocab_size()));
  at::Tensor x = torch::embedding(token_embedding, ids) + positional_embedding.narrow(0, 0, l);
  x = ln_final(transformer(x));  // [B, L, W]
  const at::Tensor eot = ids.argmax(1);  // the first position holding the row's largest id
  const at::Tensor pooled = x.index({torch::arange(b), eot});
  return {x, torch::matmul(pooled, projection.t())};
}

}  // namespace mvam::backbone
