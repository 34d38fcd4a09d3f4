#pragma once
// The policy's processor (LeRobot's config / model / processor split): everything between the robot's plain
// arrays and the model's normalised tensors. It validates observations, normalises proprio and un-normalises
// actions with dataset statistics, batches B environments, and maps instructions to the trained vocabulary.
//
//   PolicyProcessor proc(ProcessorOptions().image_height(64).image_width(64).proprio_dim(8),
//                        NormStats::from_data(all_actions), NormStats::from_data(all_proprio),
//                        {"pick up the bowl and place it back on the plate"});
//   auto batch = proc.preprocess({obs}, {"pick up the bowl and place it back on the plate"});
//   at::Tensor a = proc.unnormalize_actions(normalised);   // [B, H_a, 7] → robot units
//
// Its statistics and vocabulary travel in the checkpoint (tensors "processor/..." and JSON metadata).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>
#include <torch/arg.h>

namespace mvam::policy {

/// One environment's observation at one control step, as plain tensors (the policy does not depend on sim).
struct PolicyObservation {
  /// agentview_rgb [H, W, 3] uint8, upright (row 0 = top).
  at::Tensor agentview_rgb;
  /// proprio [D_prop] float: [ee_pos(3), ee_ori(3), gripper_states(2)] in the dataset's units (may be undefined
  /// when the policy has proprio_dim = 0).
  at::Tensor proprio;
};

/// Per-dimension mean and standard deviation; normalise = (x − mean) / std.
struct NormStats {
  at::Tensor mean;  ///< [D] float
  at::Tensor std;   ///< [D] float, > 0

  /// Identity statistics (mean 0, std 1) of width D.
  static NormStats identity(int64_t dim);
  /// Statistics of data [N, D] (or [..., D]); std is clamped below at `min_std` so constant dims stay finite.
  static NormStats from_data(const at::Tensor& data, double min_std = 1e-4);
  /// x [..., D] → (x − mean) / std.
  at::Tensor normalize(const at::Tensor& x) const;
  /// x [..., D] → x·std + mean.
  at::Tensor unnormalize(const at::Tensor& x) const;
  int64_t dim() const { return mean.defined() ? mean.size(0) : 0; }
};

struct ProcessorOptions {
  /// Expected camera image size (H, W).
  TORCH_ARG(int64_t, image_height) = 64;
  TORCH_ARG(int64_t, image_width) = 64;
  /// D_prop; 0 = the policy uses no proprio (observation.proprio is ignored).
  TORCH_ARG(int64_t, proprio_dim) = 8;
  TORCH_ARG(int64_t, action_dim) = 7;
};

/// A batch ready for the model.
struct ProcessedBatch {
  /// images [B, 3, H, W] float in [−1, 1] (backbone::frames_to_model convention).
  at::Tensor images;
  /// proprio [B, D_prop] float, normalised (undefined when proprio_dim = 0).
  at::Tensor proprio;
  /// instruction_ids [B] int64: index into the vocabulary.
  at::Tensor instruction_ids;
};

class PolicyProcessor {
 public:
  PolicyProcessor() = default;
  PolicyProcessor(const ProcessorOptions& options, NormStats action_stats, NormStats proprio_stats,
                  std::vector<std::string> instructions);

  /// Validates and batches B observations with their instructions. Throws mvam::Error naming the environment
  /// and the field for a wrong shape or dtype, NaN/Inf proprio, or an instruction not in the vocabulary.
  ProcessedBatch preprocess(const std::vector<PolicyObservation>& observations,
                            const std::vector<std::string>& instructions) const;
  /// The vocabulary index of an instruction; throws mvam::Error listing the known ones when it is unknown.
  int64_t instruction_index(const std::string& instruction) const;

  at::Tensor normalize_actions(const at::Tensor& actions) const { return action_stats_.normalize(actions); }
  at::Tensor unnormalize_actions(const at::Tensor& actions) const { return action_stats_.unnormalize(actions); }
  at::Tensor normalize_proprio(const at::Tensor& proprio) const;

  /// Tensors to store in a checkpoint: "action_mean", "action_std", "proprio_mean", "proprio_std".
  std::map<std::string, at::Tensor> state() const;
  /// JSON text {"instructions": [...], "image_height": H, "image_width": W, "proprio_dim": D_prop, "action_dim": A}.
  std::string metadata_json() const;
  /// Inverse of state() + metadata_json(); throws mvam::Error for missing keys or mismatched widths.
  static PolicyProcessor from_state(const std::map<std::string, at::Tensor>& state, const std::string& json);

  const ProcessorOptions& options() const { return options_; }
  const std::vector<std::string>& instructions() const { return instructions_; }
  const NormStats& action_stats() const { return action_stats_; }
  const NormStats& proprio_stats() const { return proprio_stats_; }

 private:
  ProcessorOptions options_;
  NormStats action_stats_, proprio_stats_;
  std::vector<std::string> instructions_;
};

}  // namespace mvam::policy
