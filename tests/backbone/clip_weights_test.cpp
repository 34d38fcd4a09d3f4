// CLIP weight files in Hugging Face and OpenAI names: the same tensors from both, every size from the shapes, and a
// one-line error naming the tensor for a missing, extra, mis-shaped or integer one.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "memoryvam/backbone/clip_weights.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"
#include "support/fixture.h"
#include "backbone/clip_golden.h"

namespace bb = mvam::backbone;

namespace {
using mvam::test::kClipGoldenDir;

// The error message of reading `f` (written to a temporary file) and building both towers, or "".
std::string error_of(const mvam::core::TensorFile& f) {
  mvam::test::TempDir dir;
  const std::string path = dir.path() + "/clip.safetensors";
  mvam::core::write_safetensors(path, f);
  try {
    const auto w = bb::read_clip_weights(path);
    bb::ClipVision v(bb::clip_vision_options(w, 4));
    bb::load_clip_vision(*v, w);
    bb::ClipText t(bb::clip_text_options(w, 4));
    bb::load_clip_text(*t, w);
  } catch (const mvam::Error& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(ClipWeights, BothNamingsGiveTheSameTowers) {
  const auto hf = bb::read_clip_weights(kClipGoldenDir + "tiny_hf.safetensors");
  const auto openai = bb::read_clip_weights(kClipGoldenDir + "tiny_openai.safetensors");
  EXPECT_EQ(hf.naming, bb::ClipNaming::kHuggingFace);
  EXPECT_EQ(openai.naming, bb::ClipNaming::kOpenAI);
  for (const auto* tower : {&hf.vision, &hf.text}) {
    const auto& other = tower == &hf.vision ? openai.vision : openai.text;
    ASSERT_EQ(tower->tensors.size(), other.tensors.size());
    for (const auto& [name, t] : tower->tensors) {
      ASSERT_TRUE(other.tensors.count(name)) << name;
      EXPECT_TRUE(torch::equal(t, other.tensors.at(name))) << name;
    }
  }
}

TEST(ClipWeights, SizesComeFromTheShapes) {
  const auto w = bb::read_clip_weights(kClipGoldenDir + "tiny_openai.safetensors");
  const auto v = bb::clip_vision_options(w, 4);
  EXPECT_EQ(v.image_size(), 32);
  EXPECT_EQ(v.patch_size(), 8);
  EXPECT_EQ(v.width(), 32);
  EXPECT_EQ(v.num_layers(), 2);
  EXPECT_EQ(v.mlp_width(), 128);
  EXPECT_EQ(v.embed_dim(), 16);
  const auto t = bb::clip_text_options(w, 4);
  EXPECT_EQ(t.context_length(), 16);
  EXPECT_EQ(t.width(), 32);
  EXPECT_EQ(t.num_layers(), 2);
  EXPECT_EQ(t.embed_dim(), 16);
  EXPECT_GT(t.vocab_size(), 512);
  // 32 is not a multiple of 64, so the head count must be given.
  EXPECT_THROW(bb::clip_vision_options(w), mvam::Error);
}

TEST(ClipWeights, ViTB32SizesAreTheDefaults) {
  const auto o = bb::ClipVisionOptions::vit_b32();
  EXPECT_EQ(o.num_tokens(), 50);
  bb::ClipVision vit(o);
  int64_t n = 0;
  for (const auto& p : vit->parameters()) n += p.numel();
  EXPECT_EQ(n, 87849216);  // OpenAI ViT-B/32's visual tower: 87 849 216 parameters
}

TEST(ClipWeights, BadTensorsAreNamed) {
  const auto base = mvam::core::read_safetensors(kClipGoldenDir + "tiny_hf.safetensors");
  EXPECT_EQ(error_of(base), "");

  auto missing = base;
  missing.tensors.erase("vision_model.post_layernorm.bias");
  EXPECT_NE(error_of(missing).find("missing tensor 'vision_model.post_layernorm.bias'"), std::string::npos);

  auto no_k = base;
  no_k.tensors.erase("text_model.encoder.layers.1.self_attn.k_proj.weight");
  EXPECT_NE(error_of(no_k).find("'text_model.encoder.layers.1.self_attn.k_proj.weight'"), std::string::npos);

  auto extra = base;
  extra.tensors["vision_model.encoder.layers.0.adapter.weight"] = torch::zeros({2});
  EXPECT_NE(error_of(extra).find("unexpected tensor 'vision_model.encoder.layers.0.adapter.weight'"), std::string::npos);

  auto shaped = base;
  shaped.tensors["text_model.final_layer_norm.weight"] = torch::ones({31});
  EXPECT_NE(error_of(shaped).find("'text_model.final_layer_norm.weight' has shape [31]"), std::string::npos);

  auto ints = base;
  ints.tensors["visual_projection.weight"] = torch::zeros({16, 32}, torch::kInt);
  EXPECT_NE(error_of(ints).find("'visual_projection.weight' is Int"), std::string::npos);

  mvam::core::TensorFile other;
  other.tensors["encoder.weight"] = torch::zeros({2});
  EXPECT_NE(error_of(other).find("not a CLIP weight file"), std::string::npos);
}

TEST(ClipWeights, OpenAINamesAreNamedInTheirOwnScheme) {
  auto f = mvam::core::read_safetensors(kClipGoldenDir + "tiny_openai.safetensors");
  f.tensors.erase("visual.transformer.resblocks.1.mlp.c_proj.bias");
  EXPECT_NE(error_of(f).find("missing tensor 'visual.transformer.resblocks.1.mlp.c_proj.bias'"), std::string::npos);
}
