#pragma once
// Frozen instruction encoder: a token sequence for the backbones' cross-attention and a pooled vector for the
// Cue Gate (the interface a CLIP/T5 text tower implements). The built-in default needs no downloaded weights.
//
//   auto te = mvam::backbone::make_text_encoder(cfg);                  // [text_encoder] kind = "hash"
//   auto t = te->encode({"pick up the bowl and place it back on the plate"});
//   // t.tokens [1, L, D_text], t.mask [1, L] (true = word), t.pooled [1, D_lang]
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

namespace mvam::core {
class Config;
}

namespace mvam::backbone {

/// An encoded batch of instructions. Rows past an instruction's last word are zero and masked out.
struct TextEncoding {
  at::Tensor tokens;  ///< [B, L, D_text], L = max_length()
  at::Tensor mask;    ///< [B, L] bool, true = a word
  at::Tensor pooled;  ///< [B, D_lang]
  TextEncoding to(const at::Device& device) const;
  /// Rows `index` [n] (int64) of every field, for batching samples that share a few instructions.
  TextEncoding index_select(const at::Tensor& index) const;
};

class TextEncoder {
 public:
  virtual ~TextEncoder() = default;
  /// Encodes each instruction (on the CPU). Deterministic: the same text always gives the same tensors.
  virtual TextEncoding encode(const std::vector<std::string>& texts) const = 0;
  virtual int64_t token_dim() const = 0;   ///< D_text
  virtual int64_t pooled_dim() const = 0;  ///< D_lang
  virtual int64_t max_length() const = 0;  ///< L
  virtual std::string name() const = 0;
};

/// [text_encoder] kind = "hash".
struct HashTextEncoderOptions {
  int64_t token_dim = 64;
  int64_t pooled_dim = 64;
  int64_t max_length = 24;
  int64_t seed = 4321;
  void validate() const;
};

/// Default text encoder: lower-cased words (split on anything not a letter or digit), each word's embedding drawn
/// from N(0, 1) with a generator seeded by FNV-1a(word) ⊕ seed (so any vocabulary works and identical words
/// share vectors), plus a sinusoidal position code of the word index (scaled by 0.5); words beyond max_length are
/// dropped. pooled = tanh(W · mean of the valid tokens) with a fixed random W [D_lang, D_text].
class HashTextEncoder : public TextEncoder {
 public:
  explicit HashTextEncoder(const HashTextEncoderOptions& options = {});
  TextEncoding encode(const std::vector<std::string>& texts) const override;
  int64_t token_dim() const override { return options_.token_dim; }
  int64_t pooled_dim() const override { return options_.pooled_dim; }
  int64_t max_length() const override { return options_.max_length; }
  std::string name() const override;

  /// The words encode() sees for one instruction.
  static std::vector<std::string> split_words(const std::string& text);

 private:
  at::Tensor word_vector(const std::string& word) const;
  HashTextEncoderOptions options_;
  at::Tensor pool_proj_;
};

/// Builds the encoder [text_encoder] names: kind "hash" (token_dim, pooled_dim, max_length, seed) or "clip"
/// (weights, vocab, merges, num_heads; the file's widths must equal token_dim / pooled_dim / max_length).
std::shared_ptr<TextEncoder> make_text_encoder(const core::Config& cfg);

}  // namespace mvam::backbone
