// The CLIP towers against OpenAI's clip/model.py on a tiny random CLIP (scripts/golden/clip_golden.py, 1e-5), CLIP's
// preprocessing against PIL, and the encoders as [frame_encoder] / [text_encoder] kind = "clip" build them.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/backbone/clip_encoders.h"
#include "memoryvam/backbone/clip_weights.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"
#include "support/fixture.h"
#include "support/error_of.h"
#include "backbone/clip_golden.h"

using mvam::test::error_of;

namespace bb = mvam::backbone;

namespace {
using mvam::test::kClipGoldenDir;

const mvam::core::TensorFile& golden() {
  static const auto f = mvam::core::read_safetensors(kClipGoldenDir + "clip_golden.safetensors");
  return f;
}
const at::Tensor& g(const std::string& name) { return golden().tensors.at(name); }

mvam::core::Config clip_config(const std::string& weights) {
  auto cfg = mvam::core::Config::load_preset("tiny");
  cfg.set("frame_encoder.kind=\"clip\"");
  cfg.set("frame_encoder.weights=\"" + weights + "\"");
  cfg.set("frame_encoder.num_heads=4");
  cfg.set("text_encoder.kind=\"clip\"");
  cfg.set("text_encoder.weights=\"" + weights + "\"");
  cfg.set("text_encoder.vocab=\"" + kClipGoldenDir + "vocab.json\"");
  cfg.set("text_encoder.merges=\"" + kClipGoldenDir + "merges.txt\"");
  cfg.set("text_encoder.num_heads=4");
  cfg.set("text_encoder.pooled_dim=16");
  return cfg;
}

}  // namespace

TEST(ClipParity, TowersMatchOpenAIModelInBothNamings) {
  torch::NoGradGuard no_grad;
  for (const char* file : {"tiny_openai.safetensors", "tiny_hf.safetensors"}) {
    const auto w = bb::read_clip_weights(kClipGoldenDir + file);
    bb::ClipVision vision(bb::clip_vision_options(w, 4));
    bb::load_clip_vision(*vision, w);
    EXPECT_TRUE(mvam::test::all_close(vision->forward(g("pixels")), g("image_embeds"), 1e-5)) << file;
    bb::ClipText text(bb::clip_text_options(w, 4));
    bb::load_clip_text(*text, w);
    const auto out = text->forward(g("text_ids"));
    EXPECT_TRUE(mvam::test::all_close(out.tokens, g("text_tokens"), 1e-5)) << file;
    EXPECT_TRUE(mvam::test::all_close(out.pooled, g("text_pooled"), 1e-5)) << file;
  }
}

TEST(ClipParity, PreprocessingMatchesPIL) {
  // 32×32 needs no resize. 40×52 (downscale + crop) and 20×27 (upscale + crop) go through two rounded passes as in
  // PIL; PIL's fixed-point weights may still round a level differently (1/255/0.26 ≈ 0.015 after normalising).
  for (int i = 0; i < 3; ++i) {
    const at::Tensor img = g("image" + std::to_string(i)).unsqueeze(0);  // uint8 [1, H, W, 3]
    const at::Tensor x = bb::clip_preprocess(img, 32);
    const at::Tensor ref = g("pixels").narrow(0, i, 1);
    const double tol = i == 1 ? 1e-6 : 0.0152;
    EXPECT_TRUE(mvam::test::all_close(x, ref, tol)) << "image" << i << " " << img.sizes();
    const double mean_diff = (x - ref).abs().mean().item<double>();
    std::printf("image%d %s: mean |diff| %.5f (%.2f 8-bit levels)\n", i, c10::str(img.sizes()).c_str(), mean_diff,
                mean_diff * 0.27 * 255);
    EXPECT_LT(mean_diff, 0.001) << "image" << i;
  }
  // The other accepted layouts give the same pixels: uint8 [B, 3, H, W] and float [-1, 1].
  const at::Tensor img = g("image0").unsqueeze(0);
  const at::Tensor a = bb::clip_preprocess(img, 32);
  EXPECT_TRUE(mvam::test::all_close(bb::clip_preprocess(img.permute({0, 3, 1, 2}).contiguous(), 32), a, 1e-6));
  const at::Tensor f = img.permute({0, 3, 1, 2}).to(torch::kFloat) / 127.5 - 1.0;
  EXPECT_TRUE(mvam::test::all_close(bb::clip_preprocess(f, 32), a, 1e-4));
}

TEST(ClipEncoders, ConfiguredEncodersMatchTheReference) {
  const auto cfg = clip_config(kClipGoldenDir + "tiny_hf.safetensors");
  const auto frames = bb::make_frame_encoder(cfg);
  EXPECT_EQ(frames->dim(), 16);
  EXPECT_EQ(frames->name().rfind("clip:tiny_hf.safetensors:", 0), 0u) << frames->name();
  // image1 is 32×32: the encoder's output is the reference embedding of the same pixels.
  EXPECT_TRUE(mvam::test::all_close(frames->encode(g("image1").unsqueeze(0)), g("image_embeds").narrow(0, 1, 1), 1e-5));

  const auto text = bb::make_text_encoder(cfg);
  EXPECT_EQ(text->token_dim(), 32);
  EXPECT_EQ(text->pooled_dim(), 16);
  EXPECT_EQ(text->max_length(), 16);
  const std::vector<std::string> texts = {"pick up the bowl and place it back on the plate",
                                          "put the bowl on the plate three times"};
  const auto enc = text->encode(texts);
  // Rows 0 and 2 of the golden strings are these two instructions.
  const at::Tensor ref_pooled = torch::stack({g("text_pooled")[0], g("text_pooled")[2]});
  EXPECT_TRUE(mvam::test::all_close(enc.pooled, ref_pooled, 1e-5));
  const at::Tensor ids = torch::stack({g("text_ids")[0], g("text_ids")[2]});
  const at::Tensor mask = torch::arange(16).unsqueeze(0) <= ids.argmax(1).unsqueeze(1);
  EXPECT_TRUE(torch::equal(enc.mask, mask));
  const at::Tensor ref_tokens = torch::stack({g("text_tokens")[0], g("text_tokens")[2]}) * mask.unsqueeze(-1);
  EXPECT_TRUE(mvam::test::all_close(enc.tokens, ref_tokens, 1e-5));
}

TEST(ClipEncoders, NormalizedEmbeddingsHaveUnitNorm) {
  auto cfg = clip_config(kClipGoldenDir + "tiny_openai.safetensors");
  cfg.set("frame_encoder.normalize=true");
  const auto frames = bb::make_frame_encoder(cfg);
  const at::Tensor e = frames->encode(g("image0").unsqueeze(0));
  EXPECT_NEAR(e.norm().item<double>(), 1.0, 1e-5);
  EXPECT_NE(frames->name().find(":normalized"), std::string::npos);
}

TEST(ClipEncoders, MissingSettingsAndSizeMismatchesAreNamed) {
  auto cfg = mvam::core::Config::load_preset("tiny");
  cfg.set("frame_encoder.kind=\"clip\"");
  EXPECT_NE(error_of([&] { bb::make_frame_encoder(cfg); }).find("frame_encoder.weights is not set"), std::string::npos);
  cfg.set("frame_encoder.weights=\"/nonexistent/ViT-B-32.safetensors\"");
  EXPECT_NE(error_of([&] { bb::make_frame_encoder(cfg); }).find("no such file"), std::string::npos);
  auto text_cfg = clip_config(kClipGoldenDir + "tiny_hf.safetensors");
  text_cfg.set("text_encoder.pooled_dim=32");
  EXPECT_NE(error_of([&] { bb::make_text_encoder(text_cfg); }).find("set text_encoder.pooled_dim = 16"),
            std::string::npos);
}
