#pragma once
// Attention over two key/value sets at once, without concatenating them.
//
// A Perceiver latent attends to the media keys and to its own keys: cat(media, own) along the key axis would copy
// every media key and value per layer and per step (2.5 MB per layer at T = 600 in the paper's Recap Compressor,
// with the streaming buffers re-copied on every frame). Only the scores are joined here: [B, H, N, M1 + M2], one
// softmax, then each block weights its own values.
//
//   at::Tensor o = mvam::nn::joint_attention(q, media_kv, media_mask, own_kv);   // [B, H, N, dh]
#include <ATen/core/Tensor.h>

#include "memoryvam/nn/attention.h"

namespace mvam::nn {

/// softmax([q k₁ᵀ, q k₂ᵀ] / √dh) [v₁; v₂], equal to scaled_dot_product_attention over the keys of `first` followed
/// by those of `second`. q [B, H, N, dh]; first / second k, v [B, H, M₁ | M₂, dh]; first_mask [B, M₁] bool
/// (true = attend) or undefined, masking the first set only. The second set is always attended, so every query
/// has a key. Returns [B, H, N, dh].
at::Tensor joint_attention(const at::Tensor& q, const KeyValue& first, const at::Tensor& first_mask,
                           const KeyValue& second);

}  // namespace mvam::nn
