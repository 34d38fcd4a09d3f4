#pragma once
// Training checkpoints: weights + resolved config + optimizer state + step + RNG state, in one safetensors file.
//
// Layout (loadable by any safetensors reader):
//   "model/<name>"      every parameter and buffer, named as in named_parameters()/named_buffers()
//   "optimizer"         U8 blob: libtorch's own serialisation of the optimizer state (bit-exact resume)
//   "rng/torch_cpu"     U8 state of libtorch's default CPU generator
//   __metadata__        format = "memoryvam-checkpoint-v1", config (TOML text), step, extra (JSON text)
// Written to a temporary name and renamed, so an interrupted save never replaces a good checkpoint.
#include <optional>
#include <string>

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

namespace mvam::core {

/// What a checkpoint carries besides the tensors.
struct CheckpointInfo {
  int64_t step = 0;
  std::string config_toml;  ///< the resolved config the model was built from
  std::string extra_json = "{}";  ///< free-form training state (data-sampler position, phase, ...)
};

/// Saves model (and optimizer when given) plus the default CPU generator's state.
void save_checkpoint(const std::string& path, const torch::nn::Module& model,
                     const torch::optim::Optimizer* optimizer, const CheckpointInfo& info);

/// Restores model weights and, when `optimizer` is given, its state; restores the CPU RNG when `restore_rng`.
/// Throws mvam::Error when the file is not a memoryvam checkpoint or does not match the model.
CheckpointInfo load_checkpoint(const std::string& path, torch::nn::Module& model,
                               torch::optim::Optimizer* optimizer, bool restore_rng = true);

/// Reads only the info (config, step, extra) of a checkpoint, e.g. to build the model before loading it.
CheckpointInfo read_checkpoint_info(const std::string& path);

/// The training phase that wrote a checkpoint, from its metadata (extra.label: "autoencoder", "stage1 memoryless",
/// "stage1 memory", "stage2 <variant>"); "" when the file does not say (written before phases were recorded).
std::string checkpoint_phase(const CheckpointInfo& info);

/// Throws mvam::Error naming the file, the phase its metadata records and what `use` needs, unless that phase
/// starts with `expected` ("autoencoder", "stage1", "stage2"). A file that records no phase is accepted.
void require_checkpoint_phase(const std::string& path, const CheckpointInfo& info, const std::string& expected,
                              const std::string& use);

}  // namespace mvam::core
