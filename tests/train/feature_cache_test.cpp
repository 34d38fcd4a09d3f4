// The Stage 2 feature cache: cached features equal recomputing them, bit for bit in the cache's grouping and to
// float32 rounding in any other batch.
#include "memoryvam/train/feature_cache.h"

#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/seed.h"
#include "support/fixture.h"
#include "support/temp_dir.h"
#include "train/synthetic_data.h"

namespace mvam::train {
namespace {

struct CacheSetup {
  policy::PolicyModel model{nullptr};
  TrainingData data;
  std::unique_ptr<data::WindowSampler> sampler;
  backbone::TextEncoding text;
};

CacheSetup setup(const std::string& backbone, const std::string& variant, const mvam::test::TempDir& dir) {
  core::Config cfg = core::Config::load_preset("tiny");
  cfg.set("run.backbone=\"" + backbone + "\"");
  cfg.set("run.variant=\"" + variant + "\"");
  core::seed_everything(3);
  CacheSetup s;
  s.model = policy::PolicyModel(cfg);
  const std::string f0 = dir.file(backbone + variant + "0.hdf5"), f1 = dir.file(backbone + variant + "1.hdf5");
  mvam::test::write_synthetic_dataset(f0, 0, 2, 12);
  mvam::test::write_synthetic_dataset(f1, 1, 2, 9);
  TrainingDataOptions o;
  o.embeddings = false;
  s.data = TrainingData::load({f0, f1}, o, &s.model->autoencoder);
  s.sampler = std::make_unique<data::WindowSampler>(
      s.data.lengths(), data::WindowOptions().context(s.model->context_frames()).horizon(4).seed(5));
  s.text = s.model->text_encoder->encode(s.data.instructions());
  return s;
}

TEST(FeatureCache, GatherEqualsRecomputingEachWindow) {
  mvam::test::TempDir dir;
  for (const std::string bb : {"unet", "dit"}) {
    for (const std::string variant : {"none", "pathway2"}) {
      SCOPED_TRACE(bb + "/" + variant);
      CacheSetup s = setup(bb, variant, dir);
      auto cache = FeatureCache::build(*s.model, s.data, *s.sampler, s.text, 11, FeatureCacheOptions{4, 1.0});
      ASSERT_TRUE(cache.has_value());
      EXPECT_EQ(cache->num_windows(), 2 * 12 + 2 * 9);
      EXPECT_GT(cache->gigabytes(), 0.0);
      // Bit for bit when recomputed in the cache's grouping (windows 4..7 are its second pass).
      const auto ep0 = s.sampler->episode_windows(0);
      const std::vector<data::Window> second(ep0.begin() + 4, ep0.begin() + 8);
      const backbone::BackboneFeatures again = window_features(*s.model, s.data, second, s.text, 11);
      const backbone::BackboneFeatures cached = cache->gather(second);
      if (bb == "unet") EXPECT_TRUE(torch::equal(cached.frame_tokens, again.frame_tokens));
      else EXPECT_TRUE(torch::equal(cached.layer_tokens.back(), again.layer_tokens.back()));
      // Windows drawn as Stage 2 draws them, recomputed as one batch of another size than the cache's: equal to
      // float32 rounding (the BLAS blocking, hence the summation order, depends on the batch size).
      constexpr double kRounding = 1e-5;
      const auto windows = s.sampler->sample(7, 6);
      const backbone::BackboneFeatures got = cache->gather(windows);
      const backbone::BackboneFeatures want = window_features(*s.model, s.data, windows, s.text, 11);
      if (bb == "unet") {
        ASSERT_TRUE(got.frame_tokens.defined());
        EXPECT_EQ(got.frame_tokens.sizes(), want.frame_tokens.sizes());
        EXPECT_TRUE(mvam::test::all_close(got.frame_tokens, want.frame_tokens, kRounding, 0.0));
        EXPECT_TRUE(got.layer_tokens.empty());
      } else {
        // Only the layers the action transformer reads (tiny: 2 decoder layers over 2 backbone blocks: both).
        ASSERT_EQ(got.layer_tokens.size(), want.layer_tokens.size());
        const int64_t L = s.model->action_transformer->options.num_layers(), Lb = got.layer_tokens.size();
        for (int64_t l = 0; l < Lb; ++l) {
          bool read = false;
          for (int64_t n = 0; n < L; ++n) read = read || n * Lb / L == l;
          ASSERT_EQ(got.layer_tokens[l].defined(), read) << "layer " << l;
          if (read)
            EXPECT_TRUE(mvam::test::all_close(got.layer_tokens[l], want.layer_tokens[l], kRounding, 0.0)) << "layer " << l;
        }
        EXPECT_FALSE(got.frame_tokens.defined());
      }
      // The pooled features exist exactly when there is a Cue Gate to read them.
      EXPECT_EQ(got.pooled.defined(), variant == "pathway2");
      if (got.pooled.defined()) EXPECT_TRUE(mvam::test::all_close(got.pooled, want.pooled, kRounding, 0.0));
    }
  }
}

TEST(FeatureCache, NoiseIsPerWindowAndCacheRefusesWhatItCannotHold) {
  mvam::test::TempDir dir;
  CacheSetup s = setup("unet", "none", dir);
  // A window's noise depends on (seed, episode, t), not on its neighbours in the batch.
  const auto w = s.sampler->episode_windows(1);
  const at::Tensor a = window_feature_noise(*s.model->backbone, {w[2], w[5]}, 4);
  const at::Tensor b = window_feature_noise(*s.model->backbone, {w[5]}, 4);
  EXPECT_TRUE(torch::equal(a[1], b[0]));
  EXPECT_FALSE(torch::equal(a[0], a[1]));
  EXPECT_FALSE(torch::equal(b, window_feature_noise(*s.model->backbone, {w[5]}, 5)));
  // Over the memory limit: no cache (Stage 2 then recomputes).
  EXPECT_FALSE(FeatureCache::build(*s.model, s.data, *s.sampler, s.text, 11, FeatureCacheOptions{4, 1e-9}).has_value());
  // A window outside the data.
  auto cache = FeatureCache::build(*s.model, s.data, *s.sampler, s.text, 11, FeatureCacheOptions{});
  data::Window bad = w[0];
  bad.t = 100;
  EXPECT_THROW(cache->gather({bad}), Error);
  // Pathway 1 features depend on trained memory: never cached.
  CacheSetup full = setup("unet", "full", dir);
  EXPECT_THROW(window_features(*full.model, full.data, w, full.text, 1), Error);
}

TEST(FeatureCache, PaysOnlyWhenTheRunDrawsAsManyWindowsAsThereAre) {
  // The reproduce's Stage 2: 1 500 steps x 16 = 24 000 draws of 37 394 windows does not pay; 4 000 steps does.
  EXPECT_FALSE(feature_cache_pays(1500 * 16, 37394, 1.0));
  EXPECT_TRUE(feature_cache_pays(4000 * 16, 37394, 1.0));
  EXPECT_TRUE(feature_cache_pays(37394, 37394, 1.0));
  EXPECT_TRUE(feature_cache_pays(4, 37394, 0.0));  // 0: always
  EXPECT_FALSE(feature_cache_pays(60000, 37394, 2.0));
}

}  // namespace
}  // namespace mvam::train
