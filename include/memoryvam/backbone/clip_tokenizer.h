#pragma once
// CLIP's byte-level BPE tokenizer (OpenAI clip/simple_tokenizer.py, which Hugging Face's CLIPTokenizer follows):
// text is cleaned (HTML entities unescaped twice, runs of whitespace collapsed, trimmed, lower-cased), split by
// CLIP's pattern (special tokens, contractions 's 't 're 've 'm 'll 'd, runs of letters, single digits, runs of
// other symbols), each piece's UTF-8 bytes mapped to printable characters and merged by rank, with "</w>" ending
// the last symbol of a word. tokenize() adds the start (49406) and end (49407) tokens and fits the context.
//
//   auto tok = mvam::backbone::ClipTokenizer::from_files("vocab.json", "merges.txt");         // Hugging Face
//   auto tok = mvam::backbone::ClipTokenizer::from_files("", "bpe_simple_vocab_16e6.txt.gz");  // OpenAI
//   std::vector<int64_t> ids = tok.tokenize("pick up the bowl", 77);  // [49406, …, 49407, 0, …], 77 ids
//
// Not replicated: ftfy.fix_text (repairs mis-decoded text; clean UTF-8 is unchanged by it); HTML entities beyond
// &amp; &lt; &gt; &quot; &apos; &#39; &nbsp; and numeric references; and for non-ASCII characters the letter / digit /
// lower-case tables are glibc's C.UTF-8 ones rather than Python's Unicode database (identical for common scripts).
#include <cstdint>
#include <map>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

namespace mvam::backbone {

class ClipTokenizer {
 public:
  /// Hugging Face: vocab.json (token → id) + merges.txt. OpenAI: vocab_path "" and the merges file, gzipped
  /// (".gz") or not; the vocabulary is then built as simple_tokenizer.py does (bytes, bytes + "</w>", merges,
  /// then <|startoftext|>, <|endoftext|>). Like both references, at most 48 894 merges are read after the
  /// header line. Errors name the file and the line.
  static ClipTokenizer from_files(const std::string& vocab_path, const std::string& merges_path);
  /// The OpenAI construction from merges alone.
  explicit ClipTokenizer(std::vector<std::pair<std::string, std::string>> merges);
  ClipTokenizer(std::unordered_map<std::string, int64_t> vocab, std::vector<std::pair<std::string, std::string>> merges);

  /// BPE ids of the cleaned text, without start / end tokens.
  std::vector<int64_t> encode(const std::string& text) const;
  /// [start] + encode(text) + [end], cut to context_length (the last kept id becomes end, as clip.tokenize's
  /// truncate=True does), then zero-padded: exactly context_length ids.
  std::vector<int64_t> tokenize(const std::string& text, int64_t context_length) const;

  int64_t start_id() const { return start_id_; }
  int64_t end_id() const { return end_id_; }
  int64_t vocab_size() const { return static_cast<int64_t>(vocab_.size()); }

  /// basic_clean + whitespace_clean + lower().
  static std::string clean(const std::string& text);
  /// CLIP's pre-tokenising pattern over cleaned text.
  static std::vector<std::string> split(const std::string& cleaned);
  /// The merged symbols of one piece (its bytes already mapped to printable characters), "</w>" on the last.
  std::vector<std::string> bpe(const std::string& piece) const;
  /// simple_tokenizer.bytes_to_unicode: byte → the UTF-8 text of its printable stand-in.
  static const std::vector<std::string>& byte_encoder();

 private:
  void set_special_ids(const std::string& origin);
  std::unordered_map<std::string, int64_t> vocab_;
  std::map<std::pair<std::string, std::string>, int64_t> ranks_;
  int64_t start_id_ = 0, end_id_ = 0;
};

}  // namespace mvam::backbone
