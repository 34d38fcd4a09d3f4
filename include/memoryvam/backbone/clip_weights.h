#pragma once
// Published CLIP weights in the two naming schemes users have, mapped onto ClipVision / ClipText:
//   - Hugging Face CLIPModel safetensors (model.safetensors): vision_model.*, text_model.*, visual_projection.weight,
//     text_projection.weight, logit_scale;
//   - OpenAI's state dict (ViT-B-32.pt) converted to safetensors by scripts/clip_convert.py: visual.conv1.weight,
//     visual.transformer.resblocks.N.*, transformer.resblocks.N.*, token_embedding.weight, positional_embedding,
//     ln_final.*, text_projection, logit_scale.
// docs/backbone.md has the whole key table. Every size comes from the tensor shapes, except the number of heads,
// which no file records: it is W / 64 (the rule of every published CLIP and of OpenAI's build_model) unless given.
//
//   auto w = mvam::backbone::read_clip_weights("ViT-B-32.safetensors");
//   mvam::backbone::ClipVision vit(mvam::backbone::clip_vision_options(w));
//   mvam::backbone::load_clip_vision(*vit, w);
#include <cstdint>
#include <map>
#include <string>

#include <ATen/core/Tensor.h>

#include "memoryvam/backbone/clip_text.h"
#include "memoryvam/backbone/clip_vision.h"

namespace mvam::backbone {

enum class ClipNaming { kHuggingFace, kOpenAI };

/// One tower's tensors under ClipVision / ClipText parameter names (float32), with the file's name of each.
struct ClipTower {
  std::map<std::string, at::Tensor> tensors;
  std::map<std::string, std::string> source;  ///< our name → the file's name (for errors)
  bool empty() const { return tensors.empty(); }
};

struct ClipWeights {
  std::string path;
  ClipNaming naming = ClipNaming::kHuggingFace;
  ClipTower vision, text;
};

/// Reads a CLIP safetensors file and maps its names. Floating tensors (F32, F16, BF16, F64) become float32;
/// position_ids buffers, logit_scale and OpenAI's three size entries are skipped; any other tensor that is not part
/// of a CLIP ViT, or an integer tensor where a weight belongs, is a one-line error naming it and the file.
ClipWeights read_clip_weights(const std::string& path);

/// Sizes of the vision tower from its shapes; num_heads = 0 means W / 64. Throws when the file has no vision tower.
ClipVisionOptions clip_vision_options(const ClipWeights& weights, int64_t num_heads = 0);
/// Sizes of the text tower from its shapes; num_heads = 0 means W / 64. Throws when the file has no text tower.
ClipTextOptions clip_text_options(const ClipWeights& weights, int64_t num_heads = 0);

/// Copies the tower into the module: a missing, extra or mis-shaped tensor is an error naming it (file's name).
void load_clip_vision(ClipVisionImpl& model, const ClipWeights& weights);
void load_clip_text(ClipTextImpl& model, const ClipWeights& weights);

/// The file's name for one of our parameter names ("transformer.blocks.3.fc1.weight" → HF or OpenAI key).
std::string clip_source_name(ClipNaming naming, bool vision, const std::string& ours);

}  // namespace mvam::backbone
