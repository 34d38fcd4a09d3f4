#include "memoryvam/memory/recap_compressor.h"

#include <algorithm>
#include <numeric>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"
#include "memoryvam/nn/embedding.h"
#include "memoryvam/nn/joint_attention.h"
#include "memoryvam/nn/packed_linear.h"

namespace mvam::memory {

namespace {
// The change sum's scale: a demonstration of ~100 frames sums ~100 terms of order 0.1 at initialisation, which
// this keeps near unit size.
constexpr double kChangeSumScale = 0.25;
}  // namespace

RecapOutput RecapOutput::none(int64_t batch, int64_t num_queries, int64_t dim, const at::TensorOptions& options) {
  return {torch::zeros({batch, num_queries, dim}, options.dtype(torch::kFloat)),
          torch::zeros({batch, num_queries}, options.dtype(torch::kBool))};
}

// ---- PerceiverBlock ----

PerceiverBlockImpl::PerceiverBlockImpl(const RecapOptions& options_) : options(options_) { reset(); }

void PerceiverBlockImpl::reset() {
  const int64_t d = options.dim();
  norm_media = register_module("norm_media", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  norm_latents = register_module("norm_latents", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  // Flamingo: bias-free q, kv and out projections.
  attn = register_module("attn", nn::Attention(nn::AttentionOptions(d, options.num_heads(), options.head_dim())
                                                   .context_dim(d).bias(false).out_bias(false)));
  ff = register_module("ff", nn::FeedForward(nn::FeedForwardOptions(d, options.ffn_mult()).pre_norm(true)));
}

nn::KeyValue PerceiverBlockImpl::media_kv(const at::Tensor& media) {
  check_shape(media, {-1, -1, options.dim()}, "recap media tokens");
  return attn->project_kv(norm_media(media));
}

LatentProjection PerceiverBlockImpl::project_latents(const at::Tensor& latents) {
  check_shape(latents, {-1, -1, options.dim()}, "recap latents");
  const at::Tensor ln = norm_latents(latents);
  return {attn->split_heads(nn::linear(attn->to_q, ln)), attn->project_kv(ln)};  // [B, H, K, dh] each
}

at::Tensor PerceiverBlockImpl::forward(const at::Tensor& latents, const nn::KeyValue& media,
                                       const at::Tensor& media_mask) {
  return forward(latents, project_latents(latents), media, media_mask);
}

at::Tensor PerceiverBlockImpl::forward(const at::Tensor& latents, const LatentProjection& own,
                                       const nn::KeyValue& media, const at::Tensor& media_mask) {
  const int64_t B = latents.size(0), K = latents.size(1);
  check_shape(latents, {B, -1, options.dim()}, "recap latents");
  check_shape(own.q, {B, options.num_heads(), K, options.head_dim()}, "recap latent queries");
  if (media_mask.defined()) check_shape(media_mask, {B, media.k.size(2)}, "recap media mask");
  // Keys/values: the normalised media tokens and the normalised latents themselves, attended jointly.
  const at::Tensor o = nn::joint_attention(own.q, media, media_mask, own.kv);  // [B, H, K, dh]
  // Residual attention (heads merged back to [B, K, H·dh]), then residual pre-norm FFN.
  at::Tensor x = latents + nn::linear(attn->to_out, o.transpose(1, 2).reshape({B, K, o.size(1) * o.size(3)}));
  return x + ff(x);
}

// ---- RecapCompressor ----

RecapCompressorImpl::RecapCompressorImpl(const RecapOptions& options_) : options(options_) { reset(); }

void RecapCompressorImpl::reset() {
  options.validate();
  const int64_t d = options.dim();
  input_proj = register_module("input_proj", torch::nn::Linear(options.d_clip(), d));
  // Learned queries and the visual-token encoding start small, as in Flamingo's randn latents.
  latents = register_parameter("latents", torch::randn({options.num_queries(), d}) * 0.02);
  token_pe = register_parameter("token_pe", torch::randn({options.tokens_per_frame(), d}) * 0.02);
  if (options.temporal_pe() == "learned")
    temporal_pe = register_parameter("temporal_pe", torch::randn({options.t_hist(), d}) * 0.02);
  if (options.standardize_input()) {
    input_mean = register_buffer("input_mean", torch::zeros({options.d_clip()}));
    input_std = register_buffer("input_std", torch::ones({options.d_clip()}));
  }
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t l = 0; l < options.num_layers(); ++l) layers->push_back(PerceiverBlock(options));
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d})));
  if (options.change_sum()) {
    // Bias-free, so a frame equal to the one before adds exactly nothing; change_out starts at zero, so the
    // compressor starts as the paper's and the sum enters as training finds it useful.
    change_proj = register_module("change_proj",
                                  torch::nn::Linear(torch::nn::LinearOptions(options.d_clip(), d).bias(false)));
    change_out = register_module("change_out", torch::nn::Linear(torch::nn::LinearOptions(d, d).bias(false)));
    torch::NoGradGuard no_grad;
    change_out->weight.zero_();
  }
}

at::Tensor RecapCompressorImpl::change_term(const at::Tensor& standardized_change) {
  const auto& c = standardized_change;
  if (c.dim() < 2 || c.size(-2) != options.tokens_per_frame() || c.size(-1) != options.d_clip())
    throw Error("recap frame change: shape " + c10::str(c.sizes()) + ", expected [..., " +
                std::to_string(options.tokens_per_frame()) + ", " + std::to_string(options.d_clip()) + "]");
  return torch::relu(nn::linear(change_proj, standardized_change)).mean(-2);
}

at::Tensor RecapCompressorImpl::change_summary(const HistoryBatch& history) {
  if (!options.change_sum()) throw Error("recap: change_summary needs recap.change_sum = true");
  const at::Tensor x = history.embeddings.dim() == 3 ? history.embeddings.unsqueeze(2) : history.embeddings;
  const int64_t B = x.size(0), T = x.size(1);
  check_shape(x, {B, T, options.tokens_per_frame(), options.d_clip()}, "recap history embeddings");
  check_shape(history.mask, {B, T}, "recap history mask");
  const at::Tensor valid = history.mask.to(torch::kBool);
  return change_summary(standardize(x.masked_fill(valid.logical_not().view({B, T, 1, 1}), 0.0)), valid);
}

at::Tensor RecapCompressorImpl::change_summary(const at::Tensor& standardized, const at::Tensor& valid) {
  if (!options.change_sum()) throw Error("recap: change_summary needs recap.change_sum = true");
  const auto& x = standardized;
  const int64_t B = x.size(0), T = x.size(1);
  check_shape(valid, {B, T}, "recap history valid");
  if (T < 2) return torch::zeros({B, options.dim()}, x.options());
  // Valid entries come first in each row, in frame order: a pair counts when both of its frames are valid.
  const at::Tensor pairs = valid.narrow(1, 1, T - 1).logical_and(valid.narrow(1, 0, T - 1));  // [B, T−1]
  const at::Tensor terms = change_term(x.narrow(1, 1, T - 1) - x.narrow(1, 0, T - 1));      // [B, T−1, d]
  return (terms * pairs.unsqueeze(2).to(terms.dtype())).sum(1) * kChangeSumScale;
}

at::Tensor RecapCompressorImpl::temporal_encoding(const at::Tensor& frame_index) {
  check_dim(frame_index, 1, "recap frame_index");
  if (options.temporal_pe() == "sinusoidal") return nn::sinusoidal_embedding(frame_index, options.dim());
  if (frame_index.numel() > 0 && frame_index.max().item<int64_t>() >= options.t_hist())
    throw Error("recap: frame index " + std::to_string(frame_index.max().item<int64_t>()) +
                " exceeds the learned temporal encoding (t_hist = " + std::to_string(options.t_hist()) +
                "); use recap.temporal_pe=\"sinusoidal\" for longer episodes");
  return temporal_pe.index_select(0, frame_index.to(torch::kLong));
}

at::Tensor RecapCompressorImpl::standardize(const at::Tensor& embeddings) const {
  if (!options.standardize_input()) return embeddings;
  if (embeddings.dim() < 1 || embeddings.size(-1) != options.d_clip())
    throw Error("recap history embeddings: shape " + c10::str(embeddings.sizes()) + ", expected [..., " +
                std::to_string(options.d_clip()) + "] (history.d_clip)");
  return (embeddings - input_mean) / input_std;
}

void RecapCompressorImpl::set_input_stats(const at::Tensor& mean, const at::Tensor& std) {
  if (!options.standardize_input())
    throw Error("recap: set_input_stats needs recap.standardize_input = true");
  check_shape(mean, {options.d_clip()}, "recap input mean");
  check_shape(std, {options.d_clip()}, "recap input std");
  if (!torch::isfinite(mean).all().item<bool>() || !(std > 0).logical_and(torch::isfinite(std)).all().item<bool>())
    throw Error("recap: input statistics must be finite with std > 0 (are the history embeddings finite?)");
  torch::NoGradGuard no_grad;
  input_mean.copy_(mean);
  input_std.copy_(std);
}

HistoryBatch RecapCompressorImpl::add_noise(const HistoryBatch& history, double sigma) const {
  if (!options.standardize_input()) return add_embedding_noise(history, sigma);
  return add_embedding_noise(history, input_std * sigma);
}

at::Tensor RecapCompressorImpl::embed_media(const at::Tensor& standardized, const at::Tensor& frame_index) {
  const int64_t B = standardized.size(0), T = standardized.size(1), P = options.tokens_per_frame(), d = options.dim();
  check_shape(standardized, {B, T, P, options.d_clip()}, "recap history embeddings");
  check_shape(frame_index, {B, T}, "recap history frame_index");
  // Project, then add the temporal (per frame) and visual-token (per token slot) encodings.
  at::Tensor h = nn::linear(input_proj, standardized);
  h = h + temporal_encoding(frame_index.reshape({-1})).to(h.dtype()).view({B, T, 1, d});
  h = h + token_pe.view({1, 1, P, d});
  return h.reshape({B, T * P, d});
}

LatentProjection RecapCompressorImpl::first_projection(int64_t batch) {
  return layers->at<PerceiverBlockImpl>(0).project_latents(
      latents.unsqueeze(0).expand({batch, options.num_queries(), options.dim()}));
}

at::Tensor RecapCompressorImpl::resample(const std::vector<nn::KeyValue>& media_kv, const at::Tensor& media_mask,
                                         int64_t batch, const LatentProjection* first, const at::Tensor& change) {
  if (static_cast<int64_t>(media_kv.size()) != options.num_layers())
    throw Error("recap: expected media keys/values for " + std::to_string(options.num_layers()) + " layers");
  if (options.change_sum() != change.defined() || (change.defined() && first))
    throw Error("recap: resample takes the change summary exactly when recap.change_sum is on, and then no "
                "precomputed first projection");
  at::Tensor x = latents.unsqueeze(0).expand({batch, options.num_queries(), options.dim()});
  if (change.defined()) {
    check_shape(change, {batch, options.dim()}, "recap change summary");
    x = x + nn::linear(change_out, change).unsqueeze(1);
  }
  for (int64_t l = 0; l < options.num_layers(); ++l) {
    auto& block = layers->at<PerceiverBlockImpl>(l);
    x = l == 0 && first ? block.forward(x, *first, media_kv[l], media_mask) : block.forward(x, media_kv[l], media_mask);
  }
  return norm(x);
}

RecapOutput RecapCompressorImpl::forward(const HistoryBatch& history_in) {
  HistoryBatch history = history_in;
  if (!history.embeddings.defined()) throw Error("recap: history.embeddings is undefined");
  if (history.embeddings.dim() == 3) history.embeddings = history.embeddings.unsqueeze(2);
  const int64_t B = history.embeddings.size(0), T = history.embeddings.size(1), P = options.tokens_per_frame();
  check_shape(history.embeddings, {B, T, P, options.d_clip()}, "recap history embeddings");
  check_shape(history.mask, {B, T}, "recap history mask");
  check_shape(history.frame_index, {B, T}, "recap history frame_index");
  // The shuffled control's permutation comes from its own generator, seeded by the history length, so the
  // control gives the same G (and the same episodes) on every run rather than following the global RNG.
  if (options.shuffle_history())
    history = shuffle_history(history, at::detail::createCPUGenerator(0x5f3759dfULL + static_cast<uint64_t>(T)));

  // Media tokens; padded ones are zeroed (so even non-finite padding cannot leak) and masked out of the keys.
  // The standardised embeddings feed both the media tokens and the change sum.
  const at::Tensor valid = history.mask.to(torch::kBool);
  const at::Tensor token_mask = valid.unsqueeze(2).expand({B, T, P}).reshape({B, T * P});
  const at::Tensor x = standardize(history.embeddings.masked_fill(valid.logical_not().view({B, T, 1, 1}), 0.0));
  at::Tensor media = embed_media(x, history.frame_index);
  media = media.masked_fill(token_mask.logical_not().unsqueeze(2), 0.0);

  std::vector<nn::KeyValue> kv;
  for (int64_t l = 0; l < options.num_layers(); ++l) kv.push_back(layers->at<PerceiverBlockImpl>(l).media_kv(media));
  RecapOutput out;
  out.tokens = resample(kv, token_mask, B, nullptr, options.change_sum() ? change_summary(x, valid) : at::Tensor());
  out.mask = valid.any(1, /*keepdim=*/true).expand({B, options.num_queries()}).contiguous();
  return out;
}

// ---- StreamingRecap ----

StreamingRecap::StreamingRecap(RecapCompressor recap, int64_t t_hist, OverflowPolicy overflow)
    : recap_(std::move(recap)), t_hist_(t_hist), overflow_(overflow) {
  if (t_hist_ < 2) throw Error("StreamingRecap: t_hist must be at least 2");
}

void StreamingRecap::reset() {
  kv_.clear();
  first_.reset();
  raw_ = at::Tensor();
  slot_frame_.clear();
  first_frame_ = prev_ = tau_ = total_ = at::Tensor();
  batch_ = tokens_ = filled_ = frames_seen_ = 0;
  next_slot_ = 1;
}

void StreamingRecap::append(const at::Tensor& x_in) {
  torch::NoGradGuard no_grad;
  const auto& o = recap_->options;
  const at::Tensor x = x_in.dim() == 2 ? x_in.unsqueeze(1) : x_in;  // [B, P, D]
  check_shape(x, {-1, o.tokens_per_frame(), o.d_clip()}, "streaming recap x_t");
  const int64_t B = x.size(0), P = o.tokens_per_frame();
  // First frame of the episode: allocate t_hist slots per layer.
  if (frames_seen_ == 0) {
    batch_ = B;
    tokens_ = P;
    const auto opts = x.options();
    kv_.clear();
    for (int64_t l = 0; l < o.num_layers(); ++l)
      kv_.push_back({torch::zeros({B, o.num_heads(), t_hist_ * P, o.head_dim()}, opts),
                     torch::zeros({B, o.num_heads(), t_hist_ * P, o.head_dim()}, opts)});
    raw_ = torch::zeros({B, t_hist_, P, o.d_clip()}, opts);
    slot_frame_.assign(t_hist_, -1);
  } else if (B != batch_) {
    throw Error("streaming recap: x_t has batch " + std::to_string(B) + " but the episode started with " +
                std::to_string(batch_) + "; call reset() first");
  }
  // Choose the slot: fill in order, then (keep first + recent) overwrite the oldest frame after the first.
  int64_t slot;
  if (filled_ < t_hist_) {
    slot = filled_++;
  } else {
    if (overflow_ != OverflowPolicy::kKeepFirstRecent)
      throw Error("streaming recap: history.overflow = \"uniform\" cannot be streamed past t_hist; use "
                  "\"keep_first_recent\" or recompute with RecapCompressor::forward");
    slot = next_slot_;
    next_slot_ = next_slot_ + 1 == t_hist_ ? 1 : next_slot_ + 1;
  }
  const int64_t t = frames_seen_++;
  // Project only the new frame, once per layer.
  const at::Tensor now = recap_->standardize(x);  // [B, P, D_clip]
  const at::Tensor index = torch::full({B, 1}, t, x.options().dtype(torch::kLong));
  const at::Tensor media = recap_->embed_media(now.unsqueeze(1), index);  // [B, P, d]
  for (int64_t l = 0; l < o.num_layers(); ++l) {
    const nn::KeyValue kv = recap_->layers->at<PerceiverBlockImpl>(l).media_kv(media);
    kv_[l].k.narrow(2, slot * P, P).copy_(kv.k);
    kv_[l].v.narrow(2, slot * P, P).copy_(kv.v);
  }
  raw_.select(1, slot).copy_(x);
  slot_frame_[slot] = t;
  // The change sum: each frame after the first brings the term of its change from the frame before; a frame that
  // leaves past the cap takes its own term with it (memory() bridges the gap it leaves).
  if (o.change_sum()) {
    if (t == 0) {
      tau_ = torch::zeros({B, t_hist_, o.dim()}, x.options());
      total_ = torch::zeros({B, o.dim()}, x.options());
      // Copies, not views: without standardize_input `now` is the caller's tensor, which it may overwrite in place.
      first_frame_ = now.clone();
      prev_ = now.clone();
    } else {
      const at::Tensor term = recap_->change_term(now - prev_);  // [B, d]
      total_ += term - tau_.select(1, slot);
      tau_.select(1, slot).copy_(term);
      prev_.copy_(now);
    }
  }
}

HistoryBatch StreamingRecap::history() const {
  if (filled_ == 0) throw Error("streaming recap: history() before any append()");
  std::vector<int64_t> order(filled_);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return slot_frame_[a] < slot_frame_[b]; });
  std::vector<int64_t> frames;
  for (int64_t s : order) frames.push_back(slot_frame_[s]);
  const auto dev = raw_.device();
  HistoryBatch h;
  h.embeddings = raw_.index_select(1, torch::tensor(order, torch::kLong).to(dev));
  h.mask = torch::ones({batch_, filled_}, torch::TensorOptions().dtype(torch::kBool).device(dev));
  h.frame_index = torch::tensor(frames, torch::kLong).to(dev).unsqueeze(0).expand({batch_, filled_}).contiguous();
  return h;
}

RecapOutput StreamingRecap::memory() {
  torch::NoGradGuard no_grad;
  const auto& o = recap_->options;
  if (filled_ == 0)
    return RecapOutput::none(std::max<int64_t>(batch_, 1), o.num_queries(), o.dim(), recap_->latents.options());
  // The shuffled control re-assigns every frame's slot, so it recomputes from the stored embeddings.
  if (o.shuffle_history()) return recap_->forward(history());
  // Every held slot is valid, so no mask is needed: attend over the filled prefix of the buffers.
  std::vector<nn::KeyValue> views;
  for (const auto& kv : kv_) views.push_back({kv.k.narrow(2, 0, filled_ * tokens_), kv.v.narrow(2, 0, filled_ * tokens_)});
  RecapOutput out;
  if (o.change_sum()) {
    // The held frames in frame order are the first, then the recent ones from the oldest (next_slot_, 1 until the
    // cap is passed): the oldest's own term pairs it with a frame no longer held, so it is replaced by the term of
    // the step from the first frame to it.
    at::Tensor change = total_;
    if (filled_ >= 2) {
      const at::Tensor oldest = recap_->standardize(raw_.select(1, next_slot_));
      change = total_ - tau_.select(1, next_slot_) + recap_->change_term(oldest - first_frame_);
    }
    out.tokens = recap_->resample(views, at::Tensor(), batch_, nullptr, change * kChangeSumScale);
  } else {
    // The first block's projection of the learned queries is the same at every step of the episode.
    if (!first_) first_ = recap_->first_projection(batch_);
    out.tokens = recap_->resample(views, at::Tensor(), batch_, &*first_);
  }
  out.mask = torch::ones({batch_, o.num_queries()}, out.tokens.options().dtype(torch::kBool));
  return out;
}

}  // namespace mvam::memory
