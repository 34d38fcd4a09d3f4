// TrainingData::load and its latent cache: a second load reads the cached latents, equal to encoding again; a
// cache from another autoencoder or another version of the dataset is rebuilt, never used.
#include "memoryvam/train/training_data.h"

#include <filesystem>

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/fingerprint.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/core/safetensors.h"
#include "memoryvam/data/latent_cache.h"
#include "support/fixture.h"
#include "support/temp_dir.h"
#include "train/synthetic_data.h"

namespace mvam::train {
namespace {

backbone::ImageAutoencoder make_autoencoder(uint64_t seed) {
  core::seed_everything(seed);
  return backbone::ImageAutoencoder(backbone::ImageAutoencoderOptions::from(core::Config::load_preset("tiny")));
}

TEST(TrainingData, LatentCacheIsReusedOnlyForTheSameAutoencoderAndDataset) {
  mvam::test::TempDir dir;
  const std::string f = dir.file("slide.hdf5");
  mvam::test::write_synthetic_dataset(f, 0, 2, 6);
  TrainingDataOptions o;
  o.embeddings = false;
  auto ae = make_autoencoder(1);
  const TrainingData first = TrainingData::load({f}, o, &ae);
  const std::string cache_path = data::latent_cache_path(f);
  ASSERT_TRUE(std::filesystem::exists(cache_path));
  // Second load: latents from the cache, equal to what encoding gives.
  const TrainingData second = TrainingData::load({f}, o, &ae);
  o.latent_cache = false;
  const TrainingData fresh = TrainingData::load({f}, o, &ae);
  o.latent_cache = true;
  for (size_t i = 0; i < first.episodes().size(); ++i) {
    EXPECT_TRUE(torch::equal(second.episodes()[i].latents, first.episodes()[i].latents));
    EXPECT_TRUE(torch::equal(fresh.episodes()[i].latents, first.episodes()[i].latents));
  }
  // Another autoencoder: the cache is rebuilt with its latents, not used.
  auto other = make_autoencoder(2);
  const TrainingData by_other = TrainingData::load({f}, o, &other);
  EXPECT_FALSE(torch::equal(by_other.episodes()[0].latents, first.episodes()[0].latents));
  EXPECT_EQ(data::read_latent_cache(cache_path)->autoencoder, core::module_fingerprint(*other) + "@" +
                                                                  std::to_string(other->options.image_size()));
  // A rewritten dataset (another demo count and content): rebuilt too.
  mvam::test::write_synthetic_dataset(f, 1, 3, 5);
  const TrainingData rewritten = TrainingData::load({f}, o, &other);
  ASSERT_EQ(rewritten.episodes().size(), 3u);
  EXPECT_EQ(rewritten.episodes()[0].latents.size(0), 5);
  EXPECT_EQ(data::read_latent_cache(cache_path)->dataset, data::dataset_fingerprint(f));
  // Loading without an autoencoder neither reads nor needs the cache.
  EXPECT_FALSE(TrainingData::load({f}, o, nullptr).episodes()[0].latents.defined());
}

}  // namespace
}  // namespace mvam::train
