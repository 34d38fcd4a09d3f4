#pragma once
// Conditioning embeddings shared by the video backbones and the action heads.
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>

namespace mvam::nn {

/// Sinusoidal features of a scalar per sample (diffusion time, noise level, frame index).
/// t [B] (any float scale) → [B, dim] = [cos(t·f_i), sin(t·f_i)], f_i = max_period^(−i/(dim/2)).
at::Tensor sinusoidal_embedding(const at::Tensor& t, int64_t dim, double max_period = 10000.0);

/// Sinusoidal features → Linear → SiLU → Linear: t [B] → [B, out_dim]. Weights: fc1 [out, freq], fc2 [out, out].
struct TimestepEmbeddingOptions {
  TimestepEmbeddingOptions(int64_t freq_dim, int64_t out_dim) : freq_dim_(freq_dim), out_dim_(out_dim) {}
  TORCH_ARG(int64_t, freq_dim);
  TORCH_ARG(int64_t, out_dim);
};

class TimestepEmbeddingImpl : public torch::nn::Cloneable<TimestepEmbeddingImpl> {
 public:
  explicit TimestepEmbeddingImpl(const TimestepEmbeddingOptions& options);
  void reset() override;
  at::Tensor forward(const at::Tensor& t);

  TimestepEmbeddingOptions options;
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(TimestepEmbedding);

/// adaLN modulation (DiT): cond [B, Dc] → SiLU → Linear → num_chunks tensors of [B, dim]
/// (shift, scale, gate, ...). Zero-initialised so a fresh block starts as the identity (adaLN-Zero).
struct AdaLNModulationOptions {
  AdaLNModulationOptions(int64_t cond_dim, int64_t dim, int64_t num_chunks)
      : cond_dim_(cond_dim), dim_(dim), num_chunks_(num_chunks) {}
  TORCH_ARG(int64_t, cond_dim);
  TORCH_ARG(int64_t, dim);
  TORCH_ARG(int64_t, num_chunks);
};

class AdaLNModulationImpl : public torch::nn::Cloneable<AdaLNModulationImpl> {
 public:
  explicit AdaLNModulationImpl(const AdaLNModulationOptions& options);
  void reset() override;
  /// cond [B, Dc] → num_chunks tensors [B, dim].
  std::vector<at::Tensor> forward(const at::Tensor& cond);

  AdaLNModulationOptions options;
  torch::nn::Linear proj{nullptr};
};
TORCH_MODULE(AdaLNModulation);

/// x [B, N, D] normalised without affine parameters, then x·(1 + scale) + shift with shift/scale [B, D].
at::Tensor modulate(const at::Tensor& x_normed, const at::Tensor& shift, const at::Tensor& scale);

}  // namespace mvam::nn
