#include "memoryvam/core/module_io.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::core {

std::map<std::string, at::Tensor> module_state(const torch::nn::Module& module) {
  std::map<std::string, at::Tensor> out;
  for (const auto& p : module.named_parameters(/*recurse=*/true)) out[p.key()] = p.value().detach();
  for (const auto& b : module.named_buffers(/*recurse=*/true)) out[b.key()] = b.value().detach();
  return out;
}

void load_module_state(torch::nn::Module& module, const std::map<std::string, at::Tensor>& state,
                       const std::string& origin) {
  auto own = module_state(module);
  std::string missing, unexpected;
  int n_missing = 0, n_unexpected = 0;
  for (const auto& [k, _] : own)
    if (!state.count(k) && n_missing++ < 5) missing += (missing.empty() ? "" : ", ") + k;
  for (const auto& [k, _] : state)
    if (!own.count(k) && n_unexpected++ < 5) unexpected += (unexpected.empty() ? "" : ", ") + k;
  if (n_missing)
    throw Error(origin + ": " + std::to_string(n_missing) + " weights missing (" + missing +
                ") — was it saved from a model with the same config?");
  if (n_unexpected)
    throw Error(origin + ": " + std::to_string(n_unexpected) + " unexpected weights (" + unexpected +
                ") — was it saved from a model with the same config?");
  for (auto& [k, dst] : own) copy_weight(dst, state.at(k), origin, k);
}

void copy_weight(at::Tensor& dst, const at::Tensor& src, const std::string& origin, const std::string& k) {
  if (src.sizes() != dst.sizes())
    throw Error(origin + ": weight '" + k + "' has shape " + shape_string(src.sizes()) + ", the model expects " +
                shape_string(dst.sizes()) + " — check the preset / config the file was saved with");
  // Same dtype, or a 16-bit float widened into a float32 weight (compact checkpoints); anything else is a file
  // that was not written for this model, and converting it silently would hide that.
  const bool widened = dst.scalar_type() == at::kFloat && (src.scalar_type() == at::kHalf ||
                                                           src.scalar_type() == at::kBFloat16);
  if (src.scalar_type() != dst.scalar_type() && !widened)
    throw Error(origin + ": weight '" + k + "' is stored as " + std::string(c10::toString(src.scalar_type())) +
                " but the model expects " + std::string(c10::toString(dst.scalar_type())) +
                " — was the file written by memoryvam for this model?");
  // A diverged run's NaN weights would surface only as NaN actions far from their cause.
  if (at::isFloatingType(src.scalar_type()) && src.numel() > 0 && !at::isfinite(src).all().item<bool>())
    throw Error(origin + ": weight '" + k + "' holds NaN or infinite values (a diverged training run or a corrupt "
                "file); use an earlier checkpoint");
  torch::NoGradGuard no_grad;
  dst.copy_(src.to(dst.scalar_type()));
}

void save_module(const torch::nn::Module& module, const std::string& path,
                 const std::map<std::string, std::string>& metadata) {
  TensorFile f;
  f.tensors = module_state(module);
  f.metadata = metadata;
  write_safetensors(path, f);
}

void load_module(torch::nn::Module& module, const std::string& path) {
  load_module_state(module, read_safetensors(path).tensors, path);
}

int64_t count_parameters(const torch::nn::Module& module, bool trainable_only) {
  int64_t n = 0;
  for (const auto& p : module.parameters(/*recurse=*/true))
    if (!trainable_only || p.requires_grad()) n += p.numel();
  return n;
}

}  // namespace mvam::core
