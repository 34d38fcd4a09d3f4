#include "memoryvam/policy/processor.h"

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::policy {

NormStats NormStats::identity(int64_t dim) {
  return {torch::zeros({dim}, torch::kFloat), torch::ones({dim}, torch::kFloat)};
}

NormStats NormStats::from_data(const at::Tensor& data, double min_std) {
  if (!data.defined() || data.dim() < 1 || data.numel() == 0) throw Error("NormStats::from_data: empty data");
  const at::Tensor flat = data.reshape({-1, data.size(-1)}).to(torch::kDouble);
  check_finite(flat, "NormStats::from_data input");
  at::Tensor std = flat.size(0) > 1 ? flat.std(0, /*unbiased=*/false) : torch::zeros({flat.size(1)}, torch::kDouble);
  return {flat.mean(0).to(torch::kFloat), std.clamp_min(min_std).to(torch::kFloat)};
}

at::Tensor NormStats::normalize(const at::Tensor& x) const {
  if (x.size(-1) != dim())
    throw Error("NormStats: last dim " + std::to_string(x.size(-1)) + " != statistics width " + std::to_string(dim()));
  return (x - mean.to(x.device())) / std.to(x.device());
}

at::Tensor NormStats::unnormalize(const at::Tensor& x) const {
  if (x.size(-1) != dim())
    throw Error("NormStats: last dim " + std::to_string(x.size(-1)) + " != statistics width " + std::to_string(dim()));
  return x * std.to(x.device()) + mean.to(x.device());
}

PolicyProcessor::PolicyProcessor(const ProcessorOptions& options, NormStats action_stats, NormStats proprio_stats,
                                 std::vector<std::string> instructions)
    : options_(options),
      action_stats_(std::move(action_stats)),
      proprio_stats_(std::move(proprio_stats)),
      instructions_(std::move(instructions)) {
  if (options_.image_height() <= 0 || options_.image_width() <= 0 || options_.proprio_dim() < 0 ||
      options_.action_dim() <= 0)
    throw Error("ProcessorOptions: image size and action_dim must be positive, proprio_dim >= 0");
  if (action_stats_.dim() != options_.action_dim())
    throw Error("PolicyProcessor: action statistics have width " + std::to_string(action_stats_.dim()) +
                ", expected action_dim " + std::to_string(options_.action_dim()));
  if (options_.proprio_dim() > 0 && proprio_stats_.dim() != options_.proprio_dim())
    throw Error("PolicyProcessor: proprio statistics have width " + std::to_string(proprio_stats_.dim()) +
                ", expected proprio_dim " + std::to_string(options_.proprio_dim()));
  if ((action_stats_.std <= 0).any().item<bool>() ||
      (options_.proprio_dim() > 0 && (proprio_stats_.std <= 0).any().item<bool>()))
    throw Error("PolicyProcessor: normalisation std must be positive; rebuild the statistics with NormStats::from_data");
}

int64_t PolicyProcessor::instruction_index(const std::string& instruction) const {
  for (size_t i = 0; i < instructions_.size(); ++i)
    if (instructions_[i] == instruction) return static_cast<int64_t>(i);
  std::string known;
  for (size_t i = 0; i < instructions_.size() && i < 12; ++i) known += (i ? "\", \"" : "\"") + instructions_[i];
  if (!instructions_.empty()) known += "\"";
  throw Error("unknown instruction \"" + instruction + "\": the policy was trained on " +
              std::to_string(instructions_.size()) + " instruction(s): " + (known.empty() ? "none" : known));
}

at::Tensor PolicyProcessor::normalize_proprio(const at::Tensor& proprio) const {
  return proprio_stats_.normalize(proprio);
}

ProcessedBatch PolicyProcessor::preprocess(const std::vector<PolicyObservation>& observations,
                                           const std::vector<std::string>& instructions) const {
  if (observations.empty()) throw Error("policy: no observations given");
  if (observations.size() != instructions.size())
    throw Error("policy: " + std::to_string(observations.size()) + " observations but " +
                std::to_string(instructions.size()) + " instructions; give one instruction per environment");
  const int64_t B = static_cast<int64_t>(observations.size());
  const int64_t H = options_.image_height(), W = options_.image_width(), P = options_.proprio_dim();
  std::vector<at::Tensor> images, proprio;
  std::vector<int64_t> ids;
  for (int64_t b = 0; b < B; ++b) {
    const auto& o = observations[b];
    const std::string env = "observation[" + std::to_string(b) + "].";
    // Image: [H, W, 3] uint8, exactly the trained size.
    check_shape(o.agentview_rgb, {H, W, 3}, env + "agentview_rgb [H, W, 3]");
    if (o.agentview_rgb.scalar_type() != torch::kByte)
      throw Error(env + "agentview_rgb: expected dtype uint8, got " + std::string(c10::toString(o.agentview_rgb.scalar_type())));
    images.push_back(o.agentview_rgb.to(torch::kCPU));
    // Proprio: [D_prop] floating point, finite.
    if (P > 0) {
      check_shape(o.proprio, {P}, env + "proprio [D_prop]");
      if (!o.proprio.is_floating_point())
        throw Error(env + "proprio: expected a float tensor, got " + std::string(c10::toString(o.proprio.scalar_type())));
      check_finite(o.proprio, env + "proprio");
      proprio.push_back(o.proprio.to(torch::kCPU, torch::kFloat));
    }
    ids.push_back(instructions_.empty() ? 0 : instruction_index(instructions[b]));
  }
  ProcessedBatch out;
  // uint8 HWC → float CHW in [−1, 1].
  out.images = torch::stack(images).permute({0, 3, 1, 2}).to(torch::kFloat).div_(127.5).sub_(1.0).contiguous();
  if (P > 0) out.proprio = proprio_stats_.normalize(torch::stack(proprio));
  out.instruction_ids = torch::tensor(ids, torch::kLong);
  return out;
}

std::map<std::string, at::Tensor> PolicyProcessor::state() const {
  std::map<std::string, at::Tensor> s{{"action_mean", action_stats_.mean}, {"action_std", action_stats_.std}};
  if (options_.proprio_dim() > 0) {
    s["proprio_mean"] = proprio_stats_.mean;
    s["proprio_std"] = proprio_stats_.std;
  }
  return s;
}

std::string PolicyProcessor::metadata_json() const {
  nlohmann::json j;
  j["instructions"] = instructions_;
  j["image_height"] = options_.image_height();
  j["image_width"] = options_.image_width();
  j["proprio_dim"] = options_.proprio_dim();
  j["action_dim"] = options_.action_dim();
  return j.dump();
}

PolicyProcessor PolicyProcessor::from_state(const std::map<std::string, at::Tensor>& state, const std::string& json) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json);
  } catch (const std::exception& e) {
    throw Error(std::string("policy processor metadata is not valid JSON: ") + e.what());
  }
  for (const char* k : {"instructions", "image_height", "image_width", "proprio_dim", "action_dim"})
    if (!j.contains(k)) throw Error(std::string("policy processor metadata lacks \"") + k + "\"");
  ProcessorOptions o;
  o.image_height(j["image_height"].get<int64_t>())
      .image_width(j["image_width"].get<int64_t>())
      .proprio_dim(j["proprio_dim"].get<int64_t>())
      .action_dim(j["action_dim"].get<int64_t>());
  auto get = [&](const std::string& k) {
    auto it = state.find(k);
    if (it == state.end()) throw Error("policy processor state lacks tensor \"" + k + "\"");
    return it->second.to(torch::kCPU, torch::kFloat);
  };
  NormStats a{get("action_mean"), get("action_std")};
  NormStats p = o.proprio_dim() > 0 ? NormStats{get("proprio_mean"), get("proprio_std")} : NormStats{};
  return PolicyProcessor(o, a, p, j["instructions"].get<std::vector<std::string>>());
}

}  // namespace mvam::policy
