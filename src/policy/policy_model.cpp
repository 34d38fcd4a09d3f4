#include "memoryvam/policy/policy_model.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::policy {

NormalizerImpl::NormalizerImpl(int64_t action_dim_, int64_t proprio_dim_)
    : action_dim(action_dim_), proprio_dim(proprio_dim_) {
  reset();
}

void NormalizerImpl::reset() {
  action_mean = register_buffer("action_mean", torch::zeros({action_dim}));
  action_std = register_buffer("action_std", torch::ones({action_dim}));
  proprio_mean = register_buffer("proprio_mean", torch::zeros({proprio_dim}));
  proprio_std = register_buffer("proprio_std", torch::ones({proprio_dim}));
}

PolicyModelImpl::PolicyModelImpl(const core::Config& cfg) {
  memory_config = memory::MemoryConfig::from(cfg);
  kind = cfg.get<std::string>("run.backbone");
  proprio_dim_ = cfg.get_or<int64_t>("policy.proprio_dim", 0);
  if (proprio_dim_ < 0) throw Error("policy.proprio_dim must be >= 0");

  // Frozen encoders and the backbone (Pathway 1 built for "pathway1" / "full").
  frame_encoder = backbone::make_frame_encoder(cfg);
  text_encoder = backbone::make_text_encoder(cfg);
  if (frame_encoder->dim() != memory_config.history.d_clip())
    throw Error("frame_encoder.dim = " + std::to_string(frame_encoder->dim()) + " differs from history.d_clip = " +
                std::to_string(memory_config.history.d_clip()) + "; make them equal");
  autoencoder = register_module("autoencoder", backbone::ImageAutoencoder(backbone::ImageAutoencoderOptions::from(cfg)));
  backbone = backbone::make_video_backbone(cfg, memory_config.in_backbone());
  register_module("backbone", backbone->module());
  const backbone::FeatureDims fd = backbone->feature_dims();

  // Memory: Recap Compressor and Cue Gate exist only when a pathway uses G.
  if (memory_config.enabled()) {
    recap = register_module("recap", memory::RecapCompressor(memory_config.recap));
    memory::CueGateOptions go = memory_config.gate;
    if (go.d_vis() != fd.pooled_dim)
      throw Error("cue_gate.d_vis = " + std::to_string(go.d_vis()) + " but the backbone's pooled features are " +
                  std::to_string(fd.pooled_dim) + " wide; set cue_gate.d_vis (or memory." + kind +
                  ".d_vis where the preset has that table) = " + std::to_string(fd.pooled_dim));
    if (go.d_lang() != text_encoder->pooled_dim())
      throw Error("cue_gate.d_lang = " + std::to_string(go.d_lang()) + " but text_encoder.pooled_dim = " +
                  std::to_string(text_encoder->pooled_dim()) + "; make them equal");
    cue_gate = register_module("cue_gate", memory::CueGate(go));
    // Trained beside the memory in both stages when asked for; inference never calls it.
    if (memory_config.recon.ahead() > 0) ahead = register_module("ahead", memory::ReconDecoder(memory_config.recon));
  }

  // Action decoder for the backbone family; Pathway 2 decides whether it reads G.
  const int64_t K = memory_config.recap.num_queries(), d = memory_config.recap.dim();
  if (kind == "unet") {
    VideoFormerOptions vo = VideoFormerOptions::from(cfg);
    vo.in_dim(fd.token_dim).max_frames(fd.num_frames);
    video_former = register_module("video_former", VideoFormer(vo));
    DiffusionActionHeadOptions ho = DiffusionActionHeadOptions::from(cfg);
    ho.obs_dim(vo.dim())
        .mem_dim(d)
        .lang_dim(text_encoder->pooled_dim())
        .proprio_dim(proprio_dim_)
        .max_obs_tokens(fd.num_frames * vo.num_latents())
        .max_mem_tokens(K)
        .use_memory(memory_config.in_policy());
    action_head = register_module("action_head", DiffusionActionHead(ho));
  } else if (kind == "dit") {
    if (fd.layer_dims.empty()) throw Error("the DiT backbone exposes no layer tokens for the action transformer");
    for (int64_t w : fd.layer_dims)
      if (w != fd.layer_dims[0]) throw Error("action_transformer: backbone layer widths differ; expected one D_vis");
    FlowActionTransformerOptions fo = FlowActionTransformerOptions::from(cfg);
    fo.vis_dim(fd.layer_dims[0])
        .mem_dim(d)
        .lang_dim(text_encoder->pooled_dim())
        .proprio_dim(proprio_dim_)
        .use_memory(memory_config.in_policy());
    action_transformer = register_module("action_transformer", FlowActionTransformer(fo));
  } else {
    throw Error("run.backbone must be \"unet\" or \"dit\", got \"" + kind + "\"");
  }
  normalizer = register_module("normalizer", Normalizer(action_dim(), proprio_dim_));
}

int64_t PolicyModelImpl::horizon() const {
  return action_head ? action_head->options.horizon() : action_transformer->options.horizon();
}

int64_t PolicyModelImpl::action_dim() const {
  return action_head ? action_head->options.action_dim() : action_transformer->options.action_dim();
}

int64_t PolicyModelImpl::context_frames() const { return backbone->video_shape().context_frames; }

at::Tensor PolicyModelImpl::embed_frames(const at::Tensor& images) {
  torch::NoGradGuard no_grad;
  return frame_encoder->encode(images);
}

at::Tensor PolicyModelImpl::frame_latents(const at::Tensor& images) {
  torch::NoGradGuard no_grad;
  return autoencoder->to_latents(images);
}

void PolicyModelImpl::to_device(const c10::Device& device) {
  to(device);
  frame_encoder->to(device);
}

memory::RecapOutput PolicyModelImpl::no_memory(int64_t batch) const {
  return memory::RecapOutput::none(batch, memory_config.recap.num_queries(), memory_config.recap.dim(),
                                   at::TensorOptions().device(device()));
}

memory::RecapOutput PolicyModelImpl::compress(const memory::HistoryBatch& history) {
  if (!has_memory()) return no_memory(history.batch_size());
  return recap(history);
}

backbone::BackboneFeatures PolicyModelImpl::features(const PolicyBatch& batch, uint64_t seed) {
  return features(batch, backbone->feature_noise(batch.context.size(0), seed).to(batch.context.device()));
}

backbone::BackboneFeatures PolicyModelImpl::features(const PolicyBatch& batch, const at::Tensor& noise) {
  backbone::VideoConditioning cond{batch.text.tokens, batch.text.mask, {}, {}};
  if (memory_config.in_backbone()) {
    cond.memory = batch.memory.tokens;
    cond.memory_mask = batch.memory.mask;
  }
  return backbone->features_from_noise(batch.context, cond, noise);
}

namespace {
ActionCondition head_condition(VideoFormer& vf, const backbone::BackboneFeatures& f, const PolicyBatch& b) {
  return {b.text.pooled, vf(f.frame_tokens), b.memory.tokens, b.memory.mask, b.proprio};
}
FlowCondition flow_condition(const backbone::BackboneFeatures& f, const PolicyBatch& b) {
  return {f.layer_tokens, {}, b.memory.tokens, b.memory.mask, b.text.pooled, b.proprio};
}
}  // namespace

ActionLoss PolicyModelImpl::action_loss(const backbone::BackboneFeatures& features, const PolicyBatch& batch,
                                        const at::Tensor& actions, c10::optional<at::Generator> generator,
                                        int64_t noise_samples) {
  if (action_head)
    return action_head->loss(actions, head_condition(video_former, features, batch), generator, noise_samples);
  return action_transformer->loss(actions, flow_condition(features, batch), generator, noise_samples);
}

at::Tensor PolicyModelImpl::sample_actions(const backbone::BackboneFeatures& features, const PolicyBatch& batch,
                                           uint64_t seed) {
  return sample_actions(features, batch, action_noise(batch.text.pooled.size(0), seed).to(batch.text.pooled.device()));
}

at::Tensor PolicyModelImpl::sample_actions(const backbone::BackboneFeatures& features, const PolicyBatch& batch,
                                           const at::Tensor& noise) {
  if (action_head) return action_head->sample_from(head_condition(video_former, features, batch), noise);
  return action_transformer->sample_from(flow_condition(features, batch), noise);
}

at::Tensor PolicyModelImpl::action_noise(int64_t batch, uint64_t seed) const {
  at::Generator gen = at::detail::createCPUGenerator(seed);
  const int64_t dim = action_head ? action_head->options.action_dim() : action_transformer->options.action_dim();
  return at::randn({batch, horizon(), dim}, gen, torch::dtype(torch::kFloat));
}

memory::CueGateOutput PolicyModelImpl::gate(const backbone::BackboneFeatures& features, const PolicyBatch& batch) {
  if (!cue_gate) throw Error("the Cue Gate does not exist for run.variant = \"none\" (no memory)");
  return cue_gate(features.pooled, batch.memory.tokens, batch.text.pooled, batch.memory.mask);
}

std::vector<at::Tensor> PolicyModelImpl::stage2_parameters() {
  std::vector<at::Tensor> out;
  auto add = [&](const torch::nn::Module& m) {
    for (const auto& p : m.parameters()) out.push_back(p);
  };
  if (recap) add(*recap);
  for (const auto& p : backbone->memory_parameters()) out.push_back(p);
  if (cue_gate) add(*cue_gate);
  if (ahead) add(*ahead);
  if (video_former) add(*video_former);
  if (action_head) add(*action_head);
  if (action_transformer) add(*action_transformer);
  return out;
}

}  // namespace mvam::policy
