#include "memoryvam/backbone/text_encoder.h"

#include <cctype>
#include <cmath>

#include <torch/torch.h>

#include "memoryvam/backbone/clip_encoders.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/embedding.h"

namespace mvam::backbone {

TextEncoding TextEncoding::to(const at::Device& device) const {
  return {tokens.to(device), mask.to(device), pooled.to(device)};
}

TextEncoding TextEncoding::index_select(const at::Tensor& index) const {
  return {tokens.index_select(0, index), mask.index_select(0, index), pooled.index_select(0, index)};
}

void HashTextEncoderOptions::validate() const {
  if (token_dim <= 0 || token_dim % 2 || pooled_dim <= 0 || max_length <= 0)
    throw Error("text_encoder: token_dim (even), pooled_dim and max_length must be positive");
}

HashTextEncoder::HashTextEncoder(const HashTextEncoderOptions& options) : options_(options) {
  options_.validate();
  auto gen = at::detail::createCPUGenerator(static_cast<uint64_t>(options_.seed) ^ 0x9e3779b97f4a7c15ULL);
  pool_proj_ = torch::randn({options_.pooled_dim, options_.token_dim}, gen, torch::kFloat) /
               std::sqrt(static_cast<double>(options_.token_dim));
}

std::vector<std::string> HashTextEncoder::split_words(const std::string& text) {
  std::vector<std::string> words;
  std::string cur;
  for (unsigned char ch : text) {
    if (std::isalnum(ch)) {
      cur.push_back(static_cast<char>(std::tolower(ch)));
    } else if (!cur.empty()) {
      words.push_back(cur);
      cur.clear();
    }
  }
  if (!cur.empty()) words.push_back(cur);
  return words;
}

at::Tensor HashTextEncoder::word_vector(const std::string& word) const {
  // FNV-1a of the word, mixed with the seed: a stable vector per word, no vocabulary needed.
  uint64_t h = 1469598103934665603ULL;
  for (unsigned char ch : word) {
    h ^= ch;
    h *= 1099511628211ULL;
  }
  auto gen = at::detail::createCPUGenerator(h ^ static_cast<uint64_t>(options_.seed));
  return torch::randn({options_.token_dim}, gen, torch::kFloat);
}

TextEncoding HashTextEncoder::encode(const std::vector<std::string>& texts) const {
  torch::NoGradGuard no_grad;
  const int64_t b = static_cast<int64_t>(texts.size()), L = options_.max_length, D = options_.token_dim;
  at::Tensor tokens = torch::zeros({b, L, D});
  at::Tensor mask = torch::zeros({b, L}, torch::kBool);
  const at::Tensor pos = 0.5 * nn::sinusoidal_embedding(torch::arange(L, torch::kFloat), D);  // [L, D]
  for (int64_t i = 0; i < b; ++i) {
    const auto words = split_words(texts[i]);
    if (words.empty()) throw Error("text encoder: instruction " + std::to_string(i) + " has no words");
    const int64_t n = std::min<int64_t>(L, static_cast<int64_t>(words.size()));
    for (int64_t j = 0; j < n; ++j) tokens[i][j].copy_(word_vector(words[j]) + pos[j]);
    mask[i].narrow(0, 0, n).fill_(true);
  }
  const at::Tensor m = mask.unsqueeze(-1).to(torch::kFloat);
  const at::Tensor mean = (tokens * m).sum(1) / m.sum(1);
  return {tokens, mask, torch::tanh(torch::matmul(mean, pool_proj_.t()))};
}

std::string HashTextEncoder::name() const {
  return "hash:seed=" + std::to_string(options_.seed) + ":dim=" + std::to_string(options_.token_dim) +
         ":pooled=" + std::to_string(options_.pooled_dim) + ":len=" + std::to_string(options_.max_length);
}

std::shared_ptr<TextEncoder> make_text_encoder(const core::Config& cfg) {
  const std::string kind = cfg.get_or<std::string>("text_encoder.kind", "hash");
  if (kind == "clip") {
    ClipTextEncoderOptions o;
    o.weights = cfg.get_or<std::string>("text_encoder.weights", "");
    o.vocab = cfg.get_or<std::string>("text_encoder.vocab", "");
    o.merges = cfg.get_or<std::string>("text_encoder.merges", "");
    o.num_heads = cfg.get_or<int64_t>("text_encoder.num_heads", 0);
    auto enc = std::make_shared<ClipTextEncoder>(o);
    // The backbones and the Cue Gate size themselves from these keys: they must say what the file has.
    const std::vector<std::pair<std::string, int64_t>> sizes = {{"text_encoder.token_dim", enc->token_dim()},
                                                                {"text_encoder.pooled_dim", enc->pooled_dim()},
                                                                {"text_encoder.max_length", enc->max_length()}};
    for (const auto& [key, n] : sizes)
      if (cfg.has(key) && cfg.get<int64_t>(key) != n)
        throw Error(key + " = " + std::to_string(cfg.get<int64_t>(key)) + " but the CLIP text tower in " + o.weights +
                    " gives " + std::to_string(n) + "; set " + key + " = " + std::to_string(n) +
                    (key == "text_encoder.pooled_dim" ? " (and cue_gate.d_lang)" : ""));
    return enc;
  }
  if (kind != "hash")
    throw Error("text_encoder.kind \"" + kind + "\" is unknown; use \"hash\" (built in) or \"clip\" (with weights)");
  HashTextEncoderOptions o;
  o.token_dim = cfg.get_or<int64_t>("text_encoder.token_dim", o.token_dim);
  o.pooled_dim = cfg.get_or<int64_t>("text_encoder.pooled_dim", o.pooled_dim);
  o.max_length = cfg.get_or<int64_t>("text_encoder.max_length", o.max_length);
  o.seed = cfg.get_or<int64_t>("text_encoder.seed", o.seed);
  return std::make_shared<HashTextEncoder>(o);
}

}  // namespace mvam::backbone
