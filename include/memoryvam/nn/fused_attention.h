#pragma once
// Attention in one pass over each query row, on the CPU, for inference.
//
// The reference attention (nn::reference_attention) is two batched matrix products around a softmax. Its heads are
// tiny here — an 8-frame temporal attention is 64 GEMMs of 8 × 32 × 8 — so libtorch pays for the strided copies
// that fold [B, H] into a batch, one BLAS call per head, a score tensor, a softmax and a mask add; measured on the
// small preset's UNet, 1.8 ms of its backbone's 11.6 ms went to 2 MFLOP of attention products. This kernel reads
// q, k and v where they lie, four query rows at a time (each key and value row loaded once for the four), keeps the
// rows' scores in a scratch line, takes one vectorised exponential per vector of keys and accumulates the output
// rows in registers. Compiled for AVX-512, AVX2 + FMA and plain SSE; the widest the CPU has runs.
//
//   if (mvam::nn::fused_attention_applies(q, {{k, v, mask}}))
//     o = mvam::nn::fused_attention(q, {{k, v, mask}});   // [B, H, N, dh]
//
// It records no autograd graph, so training keeps the reference path; it sums in another order than the BLAS, so
// it equals the reference to float rounding (tests/nn/fused_attention_test.cpp), not bit for bit. Deterministic:
// each output row is summed by one thread in a fixed order.
#include <vector>

#include <ATen/core/Tensor.h>

#include "memoryvam/nn/simd_limit.h"

namespace mvam::nn {

/// One block of keys and values, split into heads. A query attends to the keys of all its blocks under one softmax.
struct KeyBlock {
  at::Tensor k, v;  ///< [B, H, M, dh] each; any strides with a unit last-dimension stride
  /// [B, M] bool or integer (nonzero = attend), [B, M] / [B, 1, 1, M] floating point: an additive bias (0 or −inf),
  /// or undefined (every key attended).
  at::Tensor mask;
};

/// Whether fused_attention can compute this: float32 CPU tensors, dh a multiple of 8 and at most 128, unit stride
/// along dh, and no gradient to record (grad mode off, or no operand requires one).
bool fused_attention_applies(const at::Tensor& q, const std::vector<KeyBlock>& blocks);

/// softmax(q kᵀ / √dh + mask) v, the softmax taken over every block's keys together. q [B, H, N, dh]. A row whose
/// keys are all masked gives zeros, as the reference does. Returns [B, H, N, dh], a view of [B, N, H, dh] memory,
/// so merging the heads back to [B, N, H·dh] is free.
at::Tensor fused_attention(const at::Tensor& q, const std::vector<KeyBlock>& blocks,
                           SimdLimit limit = SimdLimit::kWidest);

}  // namespace mvam::nn
