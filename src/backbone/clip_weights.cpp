#include "memoryvam/backbone/clip_weights.h"

#include <array>
#include <cmath>
#include <optional>
#include <set>
#include <vector>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"
#include "memoryvam/core/shape.h"

namespace mvam::backbone {
namespace {

// One name in the three schemes: ours (ClipVision / ClipText parameters), Hugging Face, OpenAI.
struct Rule {
  const char* ours;
  const char* hf;
  const char* openai;
};

const std::vector<Rule> kVisionTop = {
    {"class_embedding", "vision_model.embeddings.class_embedding", "visual.class_embedding"},
    {"patch_embedding", "vision_model.embeddings.patch_embedding.weight", "visual.conv1.weight"},
    {"positional_embedding", "vision_model.embeddings.position_embedding.weight", "visual.positional_embedding"},
    {"ln_pre.weight", "vision_model.pre_layrnorm.weight", "visual.ln_pre.weight"},  // sic: HF's spelling
    {"ln_pre.bias", "vision_model.pre_layrnorm.bias", "visual.ln_pre.bias"},
    {"ln_post.weight", "vision_model.post_layernorm.weight", "visual.ln_post.weight"},
    {"ln_post.bias", "vision_model.post_layernorm.bias", "visual.ln_post.bias"},
    {"projection", "visual_projection.weight", "visual.proj"},  // OpenAI stores it as [W, D]
};
const std::vector<Rule> kTextTop = {
    {"token_embedding", "text_model.embeddings.token_embedding.weight", "token_embedding.weight"},
    {"positional_embedding", "text_model.embeddings.position_embedding.weight", "positional_embedding"},
    {"ln_final.weight", "text_model.final_layer_norm.weight", "ln_final.weight"},
    {"ln_final.bias", "text_model.final_layer_norm.bias", "ln_final.bias"},
    {"projection", "text_projection.weight", "text_projection"},  // OpenAI stores it as [W, D]
};
// Within block i (ours: transformer.blocks.i.). Hugging Face splits in_proj into q_proj, k_proj, v_proj.
const std::vector<Rule> kBlock = {
    {"ln_1.weight", "layer_norm1.weight", "ln_1.weight"},
    {"ln_1.bias", "layer_norm1.bias", "ln_1.bias"},
    {"in_proj.weight", "self_attn.q_proj.weight", "attn.in_proj_weight"},
    {"in_proj.bias", "self_attn.q_proj.bias", "attn.in_proj_bias"},
    {"out_proj.weight", "self_attn.out_proj.weight", "attn.out_proj.weight"},
    {"out_proj.bias", "self_attn.out_proj.bias", "attn.out_proj.bias"},
    {"ln_2.weight", "layer_norm2.weight", "ln_2.weight"},
    {"ln_2.bias", "layer_norm2.bias", "ln_2.bias"},
    {"fc1.weight", "mlp.fc1.weight", "mlp.c_fc.weight"},
    {"fc1.bias", "mlp.fc1.bias", "mlp.c_fc.bias"},
    {"fc2.weight", "mlp.fc2.weight", "mlp.c_proj.weight"},
    {"fc2.bias", "mlp.fc2.bias", "mlp.c_proj.bias"},
};
const char* kOurBlocks = "transformer.blocks.";
const std::set<std::string> kSkipped = {"logit_scale", "vision_model.embeddings.position_ids",
                                        "text_model.embeddings.position_ids", "input_resolution", "context_length",
                                        "vocab_size"};

const char* pick(const Rule& r, ClipNaming n) { return n == ClipNaming::kHuggingFace ? r.hf : r.openai; }
std::string block_prefix(ClipNaming n, bool vision) {
  if (n == ClipNaming::kHuggingFace) return vision ? "vision_model.encoder.layers." : "text_model.encoder.layers.";
  return vision ? "visual.transformer.resblocks." : "transformer.resblocks.";
}
bool starts_with(const std::string& s, const std::string& p) { return s.compare(0, p.size(), p) == 0; }

struct Mapped {
  bool vision = true;
  std::string ours;
  int part = -1;           // 0/1/2: Hugging Face's q/k/v slice of in_proj
  bool transpose = false;  // OpenAI's [W, D] projections
};

std::optional<Mapped> map_key(ClipNaming n, const std::string& key) {
  for (bool vision : {true, false}) {
    for (const Rule& r : vision ? kVisionTop : kTextTop)
      if (key == pick(r, n))
        return Mapped{vision, r.ours, -1, n == ClipNaming::kOpenAI && std::string(r.ours) == "projection"};
    const std::string prefix = block_prefix(n, vision);
    if (!starts_with(key, prefix)) continue;
    const std::string rest = key.substr(prefix.size());
    const size_t dot = rest.find('.');
    if (dot == std::string::npos || dot == 0 || rest.find_first_not_of("0123456789") != dot) return std::nullopt;
    const std::string layer = rest.substr(0, dot), suffix = rest.substr(dot + 1);
    const std::string ours = std::string(kOurBlocks) + layer + ".";
    if (n == ClipNaming::kHuggingFace) {
      for (int part = 0; part < 3; ++part)
        for (const char* kind : {"weight", "bias"})
          if (suffix == std::string("self_attn.") + "qkv"[part] + "_proj." + kind)
            return Mapped{vision, ours + "in_proj." + kind, part, false};
    }
    for (const Rule& r : kBlock)
      if (suffix == pick(r, n)) return Mapped{vision, ours + r.ours, -1, false};
    return std::nullopt;
  }
  return std::nullopt;
}

ClipNaming detect_naming(const core::TensorFile& f, const std::string& path) {
  for (const auto& [key, t] : f.tensors)
    if (starts_with(key, "vision_model.") || starts_with(key, "text_model.") || key == "visual_projection.weight")
      return ClipNaming::kHuggingFace;
  for (const auto& [key, t] : f.tensors)
    if (starts_with(key, "visual.") || key == "token_embedding.weight" || starts_with(key, "transformer.resblocks."))
      return ClipNaming::kOpenAI;
  throw Error(path + ": not a CLIP weight file (no Hugging Face vision_model.* / text_model.* or OpenAI visual.* / "
                     "token_embedding.weight tensors); give a CLIPModel model.safetensors or a file made by "
                     "scripts/clip_convert.py");
}

const at::Tensor& need(const ClipTower& tower, const ClipWeights& w, bool vision, const std::string& ours) {
  const auto it = tower.tensors.find(ours);
  if (it == tower.tensors.end())
    throw Error(w.path + ": missing tensor '" + clip_source_name(w.naming, vision, ours) + "'");
  return it->second;
}

int64_t count_layers(const ClipTower& tower) {
  int64_t n = 0;
  for (const auto& [name, t] : tower.tensors)
    if (starts_with(name, kOurBlocks)) n = std::max<int64_t>(n, std::stoll(name.substr(std::string(kOurBlocks).size())) + 1);
  return n;
}

int64_t heads_for(int64_t width, int64_t num_heads, const std::string& what) {
  if (num_heads > 0) return num_heads;
  if (width % 64)
    throw Error(what + " is " + std::to_string(width) + " wide, not a multiple of 64, so its head count cannot be "
                "inferred; set " + (what.rfind("vision", 0) == 0 ? "frame_encoder" : "text_encoder") + ".num_heads");
  return width / 64;
}

void load_tower(torch::nn::Module& model, const ClipWeights& w, bool vision) {
  const ClipTower& tower = vision ? w.vision : w.text;
  torch::NoGradGuard no_grad;
  std::set<std::string> used;
  for (auto& p : model.named_parameters(/*recurse=*/true)) {
    const at::Tensor& src = need(tower, w, vision, p.key());
    if (!src.sizes().equals(p.value().sizes()))
      throw Error(w.path + ": tensor '" + clip_source_name(w.naming, vision, p.key()) + "' has shape " +
                  shape_string(src.sizes()) + " but the file's other tensors make it " + shape_string(p.value().sizes()));
    p.value().copy_(src);
    used.insert(p.key());
  }
  for (const auto& [name, t] : tower.tensors)
    if (!used.count(name))
      throw Error(w.path + ": unexpected tensor '" + tower.source.at(name) + "' (the file's layer count is taken from "
                  "the highest block index; are blocks missing?)");
}

}  // namespace

std::string clip_source_name(ClipNaming naming, bool vision, const std::string& ours) {
  for (const Rule& r : vision ? kVisionTop : kTextTop)
    if (ours == r.ours) return pick(r, naming);
  if (starts_with(ours, kOurBlocks)) {
    const std::string rest = ours.substr(std::string(kOurBlocks).size());
    const size_t dot = rest.find('.');
    const std::string layer = rest.substr(0, dot), suffix = rest.substr(dot + 1);
    for (const Rule& r : kBlock)
      if (suffix == r.ours) {
        std::string name = block_prefix(naming, vision) + layer + "." + pick(r, naming);
        if (naming == ClipNaming::kHuggingFace && starts_with(suffix, "in_proj")) name += " (with k_proj, v_proj)";
        return name;
      }
  }
  return ours;
}

ClipWeights read_clip_weights(const std::string& path) {
  const core::TensorFile f = core::read_safetensors(path);
  ClipWeights w;
  w.path = path;
  w.naming = detect_naming(f, path);
  std::map<std::string, std::array<at::Tensor, 3>> parts;  // Hugging Face q/k/v slices, by (tower, our name)
  std::map<std::string, std::array<std::string, 3>> part_names;
  for (const auto& [key, t] : f.tensors) {
    if (kSkipped.count(key)) continue;
    const auto m = map_key(w.naming, key);
    if (!m)
      throw Error(path + ": unexpected tensor '" + key + "' (not part of a CLIP ViT in " +
                  (w.naming == ClipNaming::kHuggingFace ? "Hugging Face" : "OpenAI") +
                  " names; ResNet CLIPs are not supported)");
    if (!at::isFloatingType(t.scalar_type()))
      throw Error(path + ": tensor '" + key + "' is " + std::string(c10::toString(t.scalar_type())) +
                  "; CLIP weights are floating point (F32, F16 or BF16)");
    ClipTower& tower = m->vision ? w.vision : w.text;
    at::Tensor v = t.to(torch::kFloat);
    if (m->transpose) {
      check_dim(v, 2, path + ": " + key);
      v = v.t().contiguous();
    }
    if (m->part >= 0) {
      const std::string id = (m->vision ? "v:" : "t:") + m->ours;
      parts[id][m->part] = v;
      part_names[id][m->part] = key;
      tower.source[m->ours] = key;
      continue;
    }
    tower.tensors[m->ours] = v;
    tower.source[m->ours] = key;
  }
  // Hugging Face's q, k, v projections stack into one in_proj ([3W, W] and [3W]), OpenAI's layout.
  for (auto& [id, p] : parts) {
    const bool vision = id[0] == 'v';
    const std::string ours = id.substr(2);
    for (int i = 0; i < 3; ++i)
      if (!p[i].defined()) {
        std::string name = part_names[id][p[0].defined() ? 0 : (p[1].defined() ? 1 : 2)];
        name.replace(name.find("_proj.") - 1, 1, std::string(1, "qkv"[i]));
        throw Error(path + ": missing tensor '" + name + "'");
      }
    (vision ? w.vision : w.text).tensors[ours] = torch::cat({p[0], p[1], p[2]}, 0);
  }
  return w;
}

ClipVisionOptions clip_vision_options(const ClipWeights& w, int64_t num_heads) {
  if (w.vision.empty())
    throw Error(w.path + ": no vision tower in this file (no vision_model.* / visual.* tensors)");
  const at::Tensor& patch = need(w.vision, w, true, "patch_embedding");
  const at::Tensor& pos = need(w.vision, w, true, "positional_embedding");
  const at::Tensor& proj = need(w.vision, w, true, "projection");
  const at::Tensor& fc1 = need(w.vision, w, true, "transformer.blocks.0.fc1.weight");
  check_dim(patch, 4, w.path + ": " + clip_source_name(w.naming, true, "patch_embedding"));
  check_dim(pos, 2, w.path + ": " + clip_source_name(w.naming, true, "positional_embedding"));
  const int64_t width = patch.size(0), patch_size = patch.size(3);
  const auto grid = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(pos.size(0) - 1))));
  if (grid * grid + 1 != pos.size(0))
    throw Error(w.path + ": '" + clip_source_name(w.naming, true, "positional_embedding") + "' has " +
                std::to_string(pos.size(0)) + " rows, not a square grid of patches + 1 class token");
  return ClipVisionOptions()
      .image_size(grid * patch_size)
      .patch_size(patch_size)
      .width(width)
      .num_layers(count_layers(w.vision))
      .num_heads(heads_for(width, num_heads, "vision tower width"))
      .mlp_width(fc1.size(0))
      .embed_dim(proj.size(0));
}

ClipTextOptions clip_text_options(const ClipWeights& w, int64_t num_heads) {
  if (w.text.empty()) throw Error(w.path + ": no text tower in this file (no text_model.* / transformer.* tensors)");
  const at::Tensor& tok = need(w.text, w, false, "token_embedding");
  const at::Tensor& pos = need(w.text, w, false, "positional_embedding");
  const at::Tensor& proj = need(w.text, w, false, "projection");
  const at::Tensor& fc1 = need(w.text, w, false, "transformer.blocks.0.fc1.weight");
  check_dim(tok, 2, w.path + ": " + clip_source_name(w.naming, false, "token_embedding"));
  check_dim(pos, 2, w.path + ": " + clip_source_name(w.naming, false, "positional_embedding"));
  return ClipTextOptions()
      .vocab_size(tok.size(0))
      .context_length(pos.size(0))
      .width(tok.size(1))
      .num_layers(count_layers(w.text))
      .num_heads(heads_for(tok.size(1), num_heads, "text tower width"))
      .mlp_width(fc1.size(0))
      .embed_dim(proj.size(0));
}

void load_clip_vision(ClipVisionImpl& model, const ClipWeights& weights) { load_tower(model, weights, true); }
void load_clip_text(ClipTextImpl& model, const ClipWeights& weights) { load_tower(model, weights, false); }

}  // namespace mvam::backbone
