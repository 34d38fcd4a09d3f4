#include "memoryvam/core/checkpoint.h"

#include <nlohmann/json.hpp>

#include <cstring>
#include <mutex>
#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/safetensors.h"

namespace mvam::core {

namespace {

constexpr const char* kFormat = "memoryvam-checkpoint-v1";
constexpr const char* kModelPrefix = "model/";

at::Tensor bytes_to_tensor(const std::string& s) {
  at::Tensor t = at::empty({static_cast<int64_t>(s.size())}, at::kByte);
  if (!s.empty()) std::memcpy(t.data_ptr(), s.data(), s.size());
  return t;
}

std::string tensor_to_bytes(const at::Tensor& t) {
  at::Tensor c = t.contiguous();
  return std::string(static_cast<const char*>(c.data_ptr()), static_cast<size_t>(c.numel()));
}

CheckpointInfo info_from(const TensorFile& f, const std::string& path) {
  auto fmt = f.metadata.find("format");
  if (fmt == f.metadata.end() || fmt->second != kFormat)
    throw Error(path + ": not a memoryvam checkpoint (no format = " + kFormat + " in its metadata)");
  CheckpointInfo info;
  try {
    info.step = std::stoll(f.metadata.at("step"));
  } catch (const std::exception&) {
    throw Error(path + ": checkpoint metadata 'step' is missing or not an integer");
  }
  if (f.metadata.count("config")) info.config_toml = f.metadata.at("config");
  if (f.metadata.count("extra")) info.extra_json = f.metadata.at("extra");
  return info;
}

}  // namespace

void save_checkpoint(const std::string& path, const torch::nn::Module& model,
                     const torch::optim::Optimizer* optimizer, const CheckpointInfo& info) {
  TensorFile f;
  for (const auto& [k, v] : module_state(model)) f.tensors[kModelPrefix + k] = v;
  if (optimizer) {
    torch::serialize::OutputArchive archive;
    optimizer->save(archive);
    std::ostringstream os;
    archive.save_to(os);
    f.tensors["optimizer"] = bytes_to_tensor(os.str());
  }
  {
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    f.tensors["rng/torch_cpu"] = gen.get_state();
  }
  f.metadata = {{"format", kFormat},
                {"step", std::to_string(info.step)},
                {"config", info.config_toml},
                {"extra", info.extra_json}};
  write_safetensors(path, f);
}

CheckpointInfo load_checkpoint(const std::string& path, torch::nn::Module& model,
                               torch::optim::Optimizer* optimizer, bool restore_rng) {
  TensorFile f = read_safetensors(path);
  CheckpointInfo info = info_from(f, path);
  std::map<std::string, at::Tensor> weights;
  const size_t n = std::strlen(kModelPrefix);
  for (const auto& [k, v] : f.tensors)
    if (k.compare(0, n, kModelPrefix) == 0) weights[k.substr(n)] = v;
  load_module_state(model, weights, path);
  if (optimizer) {
    auto it = f.tensors.find("optimizer");
    if (it == f.tensors.end()) throw Error(path + ": checkpoint has no optimizer state; cannot resume training from it");
    std::istringstream is(tensor_to_bytes(it->second));
    torch::serialize::InputArchive archive;
    try {
      // The archive's tensors come back on the CPU; AdamW's moments go to the parameters' device (one device per
      // run), so a checkpoint written on one device resumes on another.
      archive.load_from(is, c10::Device(c10::kCPU));
      optimizer->load(archive);
      c10::Device device(c10::kCPU);
      for (const auto& group : optimizer->param_groups())
        if (!group.params().empty()) device = group.params().front().device();
      if (!device.is_cpu())
        for (auto& entry : optimizer->state())
          if (auto* s = dynamic_cast<torch::optim::AdamWParamState*>(entry.second.get())) {
            s->exp_avg(s->exp_avg().to(device));
            s->exp_avg_sq(s->exp_avg_sq().to(device));
            if (s->max_exp_avg_sq().defined()) s->max_exp_avg_sq(s->max_exp_avg_sq().to(device));
          }
    } catch (const c10::Error& e) {
      throw Error(path + ": optimizer state does not match this optimizer (" + std::string(e.what_without_backtrace()) + ")");
    }
  }
  if (restore_rng) {
    auto it = f.tensors.find("rng/torch_cpu");
    if (it != f.tensors.end()) {
      auto gen = at::detail::getDefaultCPUGenerator();
      std::lock_guard<std::mutex> lock(gen.mutex());
      gen.set_state(it->second);
    }
  }
  return info;
}

CheckpointInfo read_checkpoint_info(const std::string& path) { return info_from(read_safetensors(path), path); }

std::string checkpoint_phase(const CheckpointInfo& info) {
  const auto extra = nlohmann::json::parse(info.extra_json, nullptr, /*allow_exceptions=*/false);
  if (!extra.is_object() || !extra.contains("label") || !extra["label"].is_string()) return "";
  return extra["label"].get<std::string>();
}

void require_checkpoint_phase(const std::string& path, const CheckpointInfo& info, const std::string& expected,
                              const std::string& use) {
  const std::string phase = checkpoint_phase(info);
  if (phase.empty() || phase.compare(0, expected.size(), expected) == 0) return;
  throw Error(path + ": its metadata says the '" + phase + "' run wrote it, but " + use + " needs a " + expected +
              " checkpoint");
}

}  // namespace mvam::core
