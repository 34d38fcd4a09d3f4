// CLIP's BPE tokenizer: hand-worked words on a three-merge vocabulary, the cleaning and splitting rules, and the ids
// OpenAI's simple_tokenizer.py gives on a toy vocabulary (scripts/golden/clip_golden.py) from both file forms.
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "memoryvam/backbone/clip_tokenizer.h"
#include "memoryvam/core/error.h"
#include "support/fixture.h"
#include "support/error_of.h"
#include "backbone/clip_golden.h"

using mvam::test::error_of;

namespace bb = mvam::backbone;

namespace {
using mvam::test::kClipGoldenDir;

bb::ClipTokenizer three_merges() { return bb::ClipTokenizer({{"l", "o"}, {"lo", "w</w>"}, {"e", "r</w>"}}); }

}  // namespace

TEST(ClipTokenizer, MergesByRankByHand) {
  const auto tok = three_merges();
  // l o w e r</w>: (l,o) has rank 0 → lo w e r</w>; (lo,w) is no merge, (e,r</w>) rank 2 → lo w er</w>.
  EXPECT_EQ(tok.bpe("lower"), (std::vector<std::string>{"lo", "w", "er</w>"}));
  // l o w</w> → lo w</w> → low</w> (rank 1).
  EXPECT_EQ(tok.bpe("low"), (std::vector<std::string>{"low</w>"}));
  EXPECT_EQ(tok.bpe("x"), (std::vector<std::string>{"x</w>"}));
  // OpenAI's vocabulary: 256 bytes, 256 bytes + </w>, the merges (512, 513, 514), start 515, end 516.
  EXPECT_EQ(tok.vocab_size(), 517);
  EXPECT_EQ(tok.start_id(), 515);
  EXPECT_EQ(tok.end_id(), 516);
  EXPECT_EQ(tok.tokenize("  LOW ", 5), (std::vector<int64_t>{515, 513, 516, 0, 0}));
  // Truncation keeps the end token last.
  EXPECT_EQ(tok.tokenize("low low low low", 4), (std::vector<int64_t>{515, 513, 513, 516}));
}

TEST(ClipTokenizer, ByteEncoderMatchesBytesToUnicode) {
  const auto& enc = bb::ClipTokenizer::byte_encoder();
  EXPECT_EQ(enc['a'], "a");
  EXPECT_EQ(enc[0xE9], "\xC3\xA9");  // printable Latin-1 maps to itself (é)
  EXPECT_EQ(enc[' '], "\xC4\xA0");   // space is byte 32, the 33rd non-printable one → U+0120 (Ġ)
  EXPECT_EQ(enc[0], "\xC4\x80");     // U+0100
}

TEST(ClipTokenizer, CleansAndSplitsAsThePattern) {
  EXPECT_EQ(bb::ClipTokenizer::clean("  A&amp;amp;B \t\n C  "), "a&b c");  // unescaped twice, whitespace collapsed
  EXPECT_EQ(bb::ClipTokenizer::clean("&#65;&#x42;&lt;"), "ab<");
  EXPECT_EQ(bb::ClipTokenizer::split("it's 12 bowls!!"),
            (std::vector<std::string>{"it", "'s", "1", "2", "bowls", "!!"}));
  EXPECT_EQ(bb::ClipTokenizer::split("a<|endoftext|>b .<|endoftext|>"),
            (std::vector<std::string>{"a", "<|endoftext|>", "b", ".<|", "endoftext", "|>"}));
  EXPECT_EQ(bb::ClipTokenizer::split("we'll café"), (std::vector<std::string>{"we", "'ll", "café"}));
}

TEST(ClipTokenizerParity, MatchesOpenAIReferenceInBothFileForms) {
  std::ifstream in(kClipGoldenDir + "tokens.json");
  ASSERT_TRUE(in) << "missing " << kClipGoldenDir << "tokens.json";
  const auto golden = nlohmann::json::parse(in);
  const int64_t context = golden["context_length"];
  const auto hf = bb::ClipTokenizer::from_files(kClipGoldenDir + "vocab.json", kClipGoldenDir + "merges.txt");
  const auto openai = bb::ClipTokenizer::from_files("", kClipGoldenDir + "bpe_tiny.txt.gz");
  EXPECT_EQ(hf.vocab_size(), openai.vocab_size());
  for (size_t i = 0; i < golden["texts"].size(); ++i) {
    const std::string text = golden["texts"][i];
    const auto ids = golden["ids"][i].get<std::vector<int64_t>>();
    const auto bpe = golden["bpe"][i].get<std::vector<int64_t>>();
    EXPECT_EQ(hf.tokenize(text, context), ids) << "\"" << text << "\" (vocab.json + merges.txt)";
    EXPECT_EQ(openai.tokenize(text, context), ids) << "\"" << text << "\" (gzipped merges)";
    EXPECT_EQ(openai.encode(text), bpe) << "\"" << text << "\"";
  }
}

TEST(ClipTokenizer, BadFilesNameThemselves) {
  mvam::test::TempDir dir;
  EXPECT_NE(error_of([&] { bb::ClipTokenizer::from_files("", dir.path() + "/none.txt"); }).find("none.txt"),
            std::string::npos);
  const std::string merges = dir.path() + "/merges.txt";
  std::ofstream(merges) << "#version: 0.2\nl o\nthree parts here\n";
  EXPECT_NE(error_of([&] { bb::ClipTokenizer::from_files("", merges); }).find("line 3"), std::string::npos);
  std::ofstream(merges) << "#version: 0.2\nl o\n";
  const std::string vocab = dir.path() + "/vocab.json";
  std::ofstream(vocab) << "{\"l\": 0, \"o\": 1}";
  EXPECT_NE(error_of([&] { bb::ClipTokenizer::from_files(vocab, merges); }).find("<|startoftext|>"), std::string::npos);
  std::ofstream(vocab) << "[1, 2";
  EXPECT_NE(error_of([&] { bb::ClipTokenizer::from_files(vocab, merges); }).find("not valid JSON"), std::string::npos);
}
