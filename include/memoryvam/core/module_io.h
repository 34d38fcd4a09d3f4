#pragma once
// Whole-module weights as safetensors. Keys are libtorch's named_parameters() and named_buffers() names
// ("layers.0.attn.to_q.weight"), so a file maps one-to-one onto the module tree and onto outside code that
// follows the names documented in docs/weights.md.
#include <map>
#include <string>

#include <torch/nn/module.h>

#include "memoryvam/core/safetensors.h"

namespace mvam::core {

/// Parameters and buffers by name (detached views, not copies).
std::map<std::string, at::Tensor> module_state(const torch::nn::Module& module);

/// Copies `state` into the module. Every parameter and buffer must be present with the same shape; keys the
/// module does not have are an error too. Each value must have the module's dtype, except that float16 / bfloat16
/// values load into float32 weights (compact checkpoints); another dtype is an mvam::Error. `origin` names the source.
void load_module_state(torch::nn::Module& module, const std::map<std::string, at::Tensor>& state,
                       const std::string& origin);

/// Copies one saved tensor into a weight after the checks load_module_state makes: the same shape, and the same
/// dtype or a 16-bit float widened into float32. `origin` (the file) and `name` appear in the error.
void copy_weight(at::Tensor& dst, const at::Tensor& src, const std::string& origin, const std::string& name);
/// Saves the module's state (plus metadata) as a safetensors file, atomically.
void save_module(const torch::nn::Module& module, const std::string& path,
                 const std::map<std::string, std::string>& metadata = {});

/// Loads a file written by save_module (or any safetensors file with matching names).
void load_module(torch::nn::Module& module, const std::string& path);

/// Number of scalar parameters (optionally only those with requires_grad).
int64_t count_parameters(const torch::nn::Module& module, bool trainable_only = false);

}  // namespace mvam::core
