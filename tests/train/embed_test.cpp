// `memoryvam embed` with the CLIP frame encoder: only kind and weights set (plus the head count, which the tiny test
// tower's width 32 cannot imply), the cache holds the encoder's output and its name, and another encoder refuses it.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/backbone/frame_encoder.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/data/embedding_cache.h"
#include "memoryvam/data/hdf5_dataset.h"
#include "memoryvam/train/embed.h"
#include "support/fixture.h"
#include "train/synthetic_data.h"

namespace mvam::train {
namespace {

TEST(Embed, ClipEncoderWidthComesFromTheFile) {
  mvam::test::TempDir dir;
  const std::string file = dir.file("slide.hdf5");
  mvam::test::write_synthetic_dataset(file, 0, 2, 6);
  auto cfg = core::Config::load_preset("small");  // history.d_clip = 512; the tiny tower gives 16
  cfg.set("frame_encoder.kind=\"clip\"");
  cfg.set("frame_encoder.weights=\"" + std::string(MVAM_TEST_DATA_DIR) + "/golden/clip/tiny_openai.safetensors\"");
  cfg.set("frame_encoder.num_heads=4");
  const std::string out = embed_dataset(cfg, file);
  const auto encoder = backbone::make_frame_encoder(cfg);
  const auto cache = data::read_embedding_cache(out, encoder->name());
  EXPECT_EQ(cache.dim(), 16);
  EXPECT_EQ(cache.encoder.rfind("clip:tiny_openai.safetensors:", 0), 0u) << cache.encoder;
  const auto ep = data::read_dataset(file)[1];
  EXPECT_TRUE(mvam::test::all_close(cache.demos.at("demo_1"), encoder->encode(ep.agentview_rgb), 1e-5));
  // The built-in encoder's runs refuse this cache, naming both encoders.
  const std::string builtin = backbone::make_frame_encoder(core::Config::load_preset("small"))->name();
  try {
    data::read_embedding_cache(out, builtin);
    ADD_FAILURE() << "a CLIP cache was accepted for " << builtin;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("clip:tiny_openai"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mvam::train
