// The latent cache file: round trip, fingerprints, and refusal of files that are not latent caches.
#include "memoryvam/data/latent_cache.h"

#include <filesystem>
#include <fstream>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"
#include "support/fixture.h"
#include "support/temp_dir.h"

namespace mvam::data {
namespace {

TEST(LatentCache, RoundTripsAndNamesItsFileAfterTheDataset) {
  mvam::test::TempDir dir;
  EXPECT_EQ(latent_cache_path("/d/bowl_x3.hdf5"), "/d/bowl_x3.latents.safetensors");
  EXPECT_EQ(latent_cache_path("/d/x.bin"), "/d/x.bin.latents.safetensors");
  EXPECT_FALSE(read_latent_cache(dir.file("none.latents.safetensors")).has_value());
  LatentCache c{"ae1", "123:456", {{"demo_0", torch::randn({5, 4, 8, 8})}, {"demo_1", torch::randn({3, 4, 8, 8})}}};
  const std::string path = dir.file("a.latents.safetensors");
  write_latent_cache(path, c);
  const auto back = read_latent_cache(path);
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(back->autoencoder, "ae1");
  EXPECT_EQ(back->dataset, "123:456");
  ASSERT_EQ(back->demos.size(), 2u);
  EXPECT_TRUE(torch::equal(back->demos.at("demo_1"), c.demos.at("demo_1")));
  EXPECT_THROW(write_latent_cache(path, LatentCache{"a", "b", {{"demo_0", torch::zeros({5, 4})}}}), Error);
}

TEST(LatentCache, RefusesOtherFilesAndFingerprintsTheDatasetFile) {
  mvam::test::TempDir dir;
  // Another safetensors file under the cache's name is an error, not an empty cache.
  core::TensorFile other;
  other.tensors["demo_0"] = torch::zeros({2, 4, 8, 8});
  other.metadata["format"] = "memoryvam-embeddings-v1";
  core::write_safetensors(dir.file("b.latents.safetensors"), other);
  EXPECT_THROW(read_latent_cache(dir.file("b.latents.safetensors")), Error);
  // The dataset fingerprint changes when the file is rewritten.
  const std::string f = dir.file("d.hdf5");
  std::ofstream(f) << "abc";
  const std::string a = dataset_fingerprint(f);
  std::filesystem::last_write_time(f, std::filesystem::last_write_time(f) + std::chrono::seconds(3));
  EXPECT_NE(dataset_fingerprint(f), a);
  std::ofstream(f) << "abcd";
  EXPECT_NE(dataset_fingerprint(f), a);
  EXPECT_THROW(dataset_fingerprint(dir.file("missing.hdf5")), Error);
}

}  // namespace
}  // namespace mvam::data
