#include "memoryvam/backbone/clip_tokenizer.h"

#include <locale.h>
#include <wctype.h>
#include <zlib.h>

#include <algorithm>
#include <fstream>
#include <limits>
#include <sstream>

#include <nlohmann/json.hpp>

#include "memoryvam/core/error.h"

namespace mvam::backbone {
namespace {

// Both references read merges[1 : 49152 - 256 - 2 + 1]: the header line, then at most this many merges.
constexpr size_t kMaxMerges = 49152 - 256 - 2;
const char* kStart = "<|startoftext|>";
const char* kEnd = "<|endoftext|>";

// The bytes in the order simple_tokenizer.bytes_to_unicode() lists them: printable ranges first, then the rest.
std::vector<int> byte_order() {
  std::vector<int> bs;
  for (int b = '!'; b <= '~'; ++b) bs.push_back(b);
  for (int b = 0xA1; b <= 0xAC; ++b) bs.push_back(b);
  for (int b = 0xAE; b <= 0xFF; ++b) bs.push_back(b);
  for (int b = 0; b < 256; ++b)
    if (std::find(bs.begin(), bs.end(), b) == bs.end()) bs.push_back(b);
  return bs;
}

void append_utf8(std::string& out, char32_t c) {
  if (c < 0x80) {
    out += static_cast<char>(c);
  } else if (c < 0x800) {
    out += static_cast<char>(0xC0 | (c >> 6));
    out += static_cast<char>(0x80 | (c & 0x3F));
  } else if (c < 0x10000) {
    out += static_cast<char>(0xE0 | (c >> 12));
    out += static_cast<char>(0x80 | ((c >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (c & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (c >> 18));
    out += static_cast<char>(0x80 | ((c >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((c >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (c & 0x3F));
  }
}

// Decodes UTF-8; a malformed byte becomes U+FFFD, as Python's errors="replace" would.
std::u32string decode_utf8(const std::string& s) {
  std::u32string out;
  for (size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    const int n = c < 0x80 ? 1 : (c >> 5) == 6 ? 2 : (c >> 4) == 14 ? 3 : (c >> 3) == 30 ? 4 : 0;
    if (n == 0 || i + n > s.size()) {
      out += U'\uFFFD';
      ++i;
      continue;
    }
    char32_t cp = n == 1 ? c : c & (0x7F >> n);
    bool ok = true;
    for (int k = 1; k < n; ++k) {
      const auto d = static_cast<unsigned char>(s[i + k]);
      ok = ok && (d >> 6) == 2;
      cp = (cp << 6) | (d & 0x3F);
    }
    out += ok ? cp : U'\uFFFD';
    i += ok ? n : 1;
  }
  return out;
}

std::string encode_utf8(const std::u32string& s) {
  std::string out;
  for (char32_t c : s) append_utf8(out, c);
  return out;
}

// glibc's C.UTF-8 tables for non-ASCII characters (ASCII is classified by hand, so no global locale is touched).
locale_t utf8_locale() {
  static locale_t loc = newlocale(LC_CTYPE_MASK, "C.UTF-8", static_cast<locale_t>(nullptr));
  return loc;
}
bool is_space(char32_t c) {  // Unicode White_Space, as \s in the regex module
  return (c >= 9 && c <= 13) || c == ' ' || c == 0x85 || c == 0xA0 || c == 0x1680 || (c >= 0x2000 && c <= 0x200A) ||
         c == 0x2028 || c == 0x2029 || c == 0x202F || c == 0x205F || c == 0x3000;
}
bool is_letter(char32_t c) {
  if (c < 0x80) return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z');
  return utf8_locale() && iswalpha_l(static_cast<wint_t>(c), utf8_locale());
}
bool is_number(char32_t c) { return c >= '0' && c <= '9'; }
char32_t to_lower(char32_t c) {
  if (c < 0x80) return (c >= 'A' && c <= 'Z') ? c + 32 : c;
  return utf8_locale() ? static_cast<char32_t>(towlower_l(static_cast<wint_t>(c), utf8_locale())) : c;
}

// html.unescape for the entities instructions plausibly hold: the XML five, &nbsp; and numeric references.
std::u32string html_unescape(const std::u32string& s) {
  static const std::vector<std::pair<std::u32string, char32_t>> named = {
      {U"amp", U'&'}, {U"lt", U'<'}, {U"gt", U'>'}, {U"quot", U'"'}, {U"apos", U'\''}, {U"nbsp", 0xA0}};
  std::u32string out;
  for (size_t i = 0; i < s.size(); ++i) {
    const size_t semi = s[i] == U'&' ? s.find(U';', i + 1) : std::u32string::npos;
    if (semi == std::u32string::npos || semi - i > 10) {
      out += s[i];
      continue;
    }
    const std::u32string body = s.substr(i + 1, semi - i - 1);
    char32_t repl = 0;
    for (const auto& [name, c] : named)
      if (body == name) repl = c;
    if (!repl && body.size() > 1 && body[0] == U'#') {
      const bool hex = body[1] == U'x' || body[1] == U'X';
      const std::u32string digits = body.substr(hex ? 2 : 1);
      uint32_t v = 0;
      bool ok = !digits.empty();
      for (char32_t d : digits) {
        const int x = (d >= U'0' && d <= U'9') ? int(d - U'0')
                      : hex && (d >= U'a' && d <= U'f') ? int(d - U'a' + 10)
                      : hex && (d >= U'A' && d <= U'F') ? int(d - U'A' + 10) : -1;
        ok = ok && x >= 0 && v < 0x110000;
        v = v * (hex ? 16 : 10) + static_cast<uint32_t>(std::max(x, 0));
      }
      if (ok && v > 0 && v < 0x110000) repl = v;
    }
    if (!repl) {
      out += s[i];
      continue;
    }
    out += repl;
    i = semi;
  }
  return out;
}

std::string read_text_file(const std::string& path) {
  // gzread reads gzipped and plain files alike.
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) throw Error(path + ": cannot open the CLIP merges file; check the path (text_encoder.merges)");
  std::string out;
  char buf[1 << 16];
  int n;
  while ((n = gzread(f, buf, sizeof buf)) > 0) out.append(buf, static_cast<size_t>(n));
  const bool failed = n < 0;
  gzclose(f);
  if (failed) throw Error(path + ": corrupt gzip data; re-download the CLIP merges file");
  return out;
}

std::vector<std::pair<std::string, std::string>> read_merges(const std::string& path) {
  const std::string text = read_text_file(path);
  std::vector<std::pair<std::string, std::string>> merges;
  std::istringstream lines(text);
  std::string line;
  for (size_t no = 0; std::getline(lines, line) && merges.size() < kMaxMerges; ++no) {
    if (no == 0) continue;  // "#version: 0.2" header
    std::istringstream words(line);
    std::string a, b, extra;
    if (!(words >> a)) continue;  // blank (the file's last line)
    if (!(words >> b) || (words >> extra))
      throw Error(path + ": line " + std::to_string(no + 1) + " is not a merge of two symbols (\"a b\")");
    merges.emplace_back(a, b);
  }
  if (merges.empty()) throw Error(path + ": no merges after the header line; is this a CLIP merges file?");
  return merges;
}

}  // namespace

const std::vector<std::string>& ClipTokenizer::byte_encoder() {
  static const std::vector<std::string> table = [] {
    std::vector<std::string> t(256);
    int n = 0;
    for (int b : byte_order()) {
      const bool printable = (b >= '!' && b <= '~') || (b >= 0xA1 && b <= 0xAC) || (b >= 0xAE);
      std::string s;
      append_utf8(s, printable ? static_cast<char32_t>(b) : static_cast<char32_t>(256 + n++));
      t[static_cast<size_t>(b)] = s;
    }
    return t;
  }();
  return table;
}

ClipTokenizer::ClipTokenizer(std::vector<std::pair<std::string, std::string>> merges) {
  // simple_tokenizer.py: bytes, bytes + "</w>", one entry per merge, then the two special tokens.
  std::vector<std::string> order;
  for (int b : byte_order()) order.push_back(byte_encoder()[static_cast<size_t>(b)]);
  const size_t n = order.size();
  for (size_t i = 0; i < n; ++i) order.push_back(order[i] + "</w>");
  for (const auto& [a, b] : merges) order.push_back(a + b);
  order.push_back(kStart);
  order.push_back(kEnd);
  for (size_t i = 0; i < order.size(); ++i) vocab_[order[i]] = static_cast<int64_t>(i);  // later duplicates win, as dict(zip) does
  for (size_t i = 0; i < merges.size(); ++i) ranks_.emplace(merges[i], static_cast<int64_t>(i));
  set_special_ids("the OpenAI vocabulary");
}

ClipTokenizer::ClipTokenizer(std::unordered_map<std::string, int64_t> vocab,
                             std::vector<std::pair<std::string, std::string>> merges)
    : vocab_(std::move(vocab)) {
  for (size_t i = 0; i < merges.size(); ++i) ranks_.emplace(merges[i], static_cast<int64_t>(i));
  set_special_ids("the vocabulary");
}

void ClipTokenizer::set_special_ids(const std::string& origin) {
  for (const char* t : {kStart, kEnd})
    if (!vocab_.count(t)) throw Error(origin + " has no " + t + " token; is it a CLIP vocabulary?");
  start_id_ = vocab_.at(kStart);
  end_id_ = vocab_.at(kEnd);
}

ClipTokenizer ClipTokenizer::from_files(const std::string& vocab_path, const std::string& merges_path) {
  if (merges_path.empty()) throw Error("CLIP tokenizer: no merges file; set text_encoder.merges");
  auto merges = read_merges(merges_path);
  if (vocab_path.empty()) return ClipTokenizer(std::move(merges));
  std::ifstream in(vocab_path);
  if (!in) throw Error(vocab_path + ": cannot open the CLIP vocabulary; check the path (text_encoder.vocab)");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const nlohmann::json::exception& e) {
    throw Error(vocab_path + ": not valid JSON (" + std::string(e.what()) + "); expected Hugging Face's vocab.json");
  }
  if (!j.is_object()) throw Error(vocab_path + ": expected a JSON object of token → id (Hugging Face's vocab.json)");
  std::unordered_map<std::string, int64_t> vocab;
  for (const auto& [token, id] : j.items()) {
    if (!id.is_number_integer() || id.get<int64_t>() < 0)
      throw Error(vocab_path + ": the id of token '" + token + "' is not a non-negative integer");
    vocab[token] = id.get<int64_t>();
  }
  try {
    return ClipTokenizer(std::move(vocab), std::move(merges));
  } catch (const Error& e) {
    throw Error(vocab_path + ": " + e.what());
  }
}

std::string ClipTokenizer::clean(const std::string& text) {
  const std::u32string s = html_unescape(html_unescape(decode_utf8(text)));
  std::u32string out;
  bool pending_space = false;
  for (char32_t c : s) {
    if (is_space(c)) {
      pending_space = !out.empty();
      continue;
    }
    if (pending_space) out += U' ';
    pending_space = false;
    out += to_lower(c);
  }
  return encode_utf8(out);
}

std::vector<std::string> ClipTokenizer::split(const std::string& cleaned) {
  const std::u32string s = decode_utf8(cleaned);
  static const std::u32string start = U"<|startoftext|>", end = U"<|endoftext|>";
  static const std::vector<std::u32string> contractions = {U"s", U"t", U"re", U"ve", U"m", U"ll", U"d"};
  std::vector<std::string> pieces;
  for (size_t i = 0; i < s.size();) {
    const char32_t c = s[i];
    if (is_space(c)) {
      ++i;
      continue;
    }
    // The pattern's alternatives in order: special tokens, contractions, letters, one digit, other symbols.
    size_t len = 0;
    for (const auto* special : {&start, &end})
      if (!len && s.compare(i, special->size(), *special) == 0) len = special->size();
    if (!len && c == U'\'')
      for (const auto& tail : contractions)
        if (!len && s.compare(i + 1, tail.size(), tail) == 0) len = 1 + tail.size();
    if (!len && is_letter(c))
      while (i + len < s.size() && is_letter(s[i + len])) ++len;
    if (!len && is_number(c)) len = 1;
    if (!len)
      while (i + len < s.size() && !is_space(s[i + len]) && !is_letter(s[i + len]) && !is_number(s[i + len])) ++len;
    pieces.push_back(encode_utf8(s.substr(i, len)));
    i += len;
  }
  return pieces;
}

std::vector<std::string> ClipTokenizer::bpe(const std::string& piece) const {
  std::vector<std::string> word;
  for (char32_t c : decode_utf8(piece)) {
    std::string sym;
    append_utf8(sym, c);
    word.push_back(sym);
  }
  if (word.empty()) return {};
  word.back() += "</w>";
  while (word.size() > 1) {
    // The adjacent pair of lowest rank; stop when no pair is a merge.
    int64_t best = std::numeric_limits<int64_t>::max();
    std::pair<std::string, std::string> pair;
    for (size_t i = 0; i + 1 < word.size(); ++i) {
      const auto it = ranks_.find({word[i], word[i + 1]});
      if (it != ranks_.end() && it->second < best) {
        best = it->second;
        pair = it->first;
      }
    }
    if (best == std::numeric_limits<int64_t>::max()) break;
    std::vector<std::string> merged;
    for (size_t i = 0; i < word.size();) {
      if (i + 1 < word.size() && word[i] == pair.first && word[i + 1] == pair.second) {
        merged.push_back(pair.first + pair.second);
        i += 2;
      } else {
        merged.push_back(word[i++]);
      }
    }
    word = std::move(merged);
  }
  return word;
}

std::vector<int64_t> ClipTokenizer::encode(const std::string& text) const {
  std::vector<int64_t> ids;
  for (const std::string& piece : split(clean(text))) {
    if (piece == kStart || piece == kEnd) {
      ids.push_back(vocab_.at(piece));
      continue;
    }
    std::string mapped;
    for (unsigned char b : piece) mapped += byte_encoder()[b];
    for (const std::string& sym : bpe(mapped)) {
      const auto it = vocab_.find(sym);
      if (it == vocab_.end())
        throw Error("CLIP tokenizer: symbol '" + sym + "' of \"" + text + "\" is not in the vocabulary; do vocab and "
                    "merges come from the same tokenizer?");
      ids.push_back(it->second);
    }
  }
  return ids;
}

std::vector<int64_t> ClipTokenizer::tokenize(const std::string& text, int64_t context_length) const {
  if (context_length < 2) throw Error("CLIP tokenizer: context_length must be at least 2 (start + end)");
  std::vector<int64_t> ids = {start_id_};
  const auto body = encode(text);
  ids.insert(ids.end(), body.begin(), body.end());
  ids.push_back(end_id_);
  if (static_cast<int64_t>(ids.size()) > context_length) {
    ids.resize(static_cast<size_t>(context_length));
    ids.back() = end_id_;
  }
  ids.resize(static_cast<size_t>(context_length), 0);
  return ids;
}

}  // namespace mvam::backbone
