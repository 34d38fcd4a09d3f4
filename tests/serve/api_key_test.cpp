#include <gtest/gtest.h>

#include <fstream>

#include "memoryvam/core/error.h"
#include "memoryvam/serve/api_key.h"
#include "support/temp_dir.h"

using namespace mvam::serve;

TEST(ServeApiKey, OnlyTheExactKeyWithTheSchemeIsAuthorized) {
  const std::string key = "s3cret-key";
  EXPECT_TRUE(authorized("Api-Key s3cret-key", key));
  EXPECT_FALSE(authorized("Api-Key s3cret-kez", key));
  EXPECT_FALSE(authorized("Api-Key s3cret-key2", key));
  EXPECT_FALSE(authorized("Api-Key s3cret", key));
  EXPECT_FALSE(authorized("Api-Key ", key));
  EXPECT_FALSE(authorized("", key));
  EXPECT_FALSE(authorized("Bearer s3cret-key", key));
  EXPECT_FALSE(authorized("s3cret-key", key));
  // No key configured: everything passes.
  EXPECT_TRUE(authorized("", ""));
}

TEST(ServeApiKey, ConstantTimeEqualIsEquality) {
  EXPECT_TRUE(constant_time_equal("abc", "abc"));
  EXPECT_FALSE(constant_time_equal("abc", "abd"));
  EXPECT_FALSE(constant_time_equal("abc", "abcabc"));  // the modulo walk must not make a repeat match
  EXPECT_FALSE(constant_time_equal("abc", ""));
  EXPECT_TRUE(constant_time_equal("", ""));
}

TEST(ServeApiKey, KeyFilesAreTrimmedAndEmptyOnesRefused) {
  const mvam::test::TempDir dir;
  std::ofstream(dir.file("key")) << "  abc123\n";
  EXPECT_EQ(read_api_key_file(dir.file("key")), "abc123");
  std::ofstream(dir.file("empty")) << "\n \n";
  EXPECT_THROW(read_api_key_file(dir.file("empty")), mvam::Error);
  std::ofstream(dir.file("two")) << "a b\n";
  EXPECT_THROW(read_api_key_file(dir.file("two")), mvam::Error);
  EXPECT_THROW(read_api_key_file(dir.file("missing")), mvam::Error);
}
