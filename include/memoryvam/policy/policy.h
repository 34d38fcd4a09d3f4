#pragma once
// The closed-loop memory policy runtime (openpi's contract: reset() + infer(observation) → actions).
//
//   auto policy = mvam::policy::Policy::load("runs/stage2/checkpoints/step_00002000.safetensors");
//   policy.reset();                                       // new episode (B = 1)
//   auto out = policy.infer(obs, "pick up the bowl and place it back on the plate");
//   out.actions;      // [H_a, 7] robot units
//   out.completion;   // Cue Gate q ∈ [0, 1]
//   out.timing;       // milliseconds per stage
//
// One infer() call: preprocess (validate, normalise) → frame encoder → append x_t to the streaming memory and
// read G → backbone features at a fixed noise level (Pathway 1 gets G) → action decoder (Pathway 2 gets G) →
// Cue Gate. observe() does only the first three (used between replans so the memory sees every frame); the
// autoencoder latents of the backbone's context frames are computed at the next infer(), in one batch.
// B environments run in lockstep with reset(B) / infer_batch(); each row keeps its own memory.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/row_workers.h"
#include "memoryvam/policy/policy_model.h"
#include "memoryvam/policy/processor.h"

namespace mvam::policy {

/// RecordFunction user scopes of a call's stages, one per StageTiming field (core/op_census.h counts by them).
inline constexpr const char* kScopePreprocess = "mvam::policy::preprocess";
inline constexpr const char* kScopeFrameEncoder = "mvam::policy::frame_encoder";
inline constexpr const char* kScopeMemory = "mvam::policy::memory";
inline constexpr const char* kScopeBackbone = "mvam::policy::backbone";
inline constexpr const char* kScopeAction = "mvam::policy::action";
inline constexpr const char* kScopeGate = "mvam::policy::gate";
inline constexpr const char* kScopePostprocess = "mvam::policy::postprocess";

/// Milliseconds spent in each stage of one call (wall clock, whole batch).
struct StageTiming {
  double preprocess_ms = 0, frame_encoder_ms = 0, memory_ms = 0, backbone_ms = 0, action_ms = 0, gate_ms = 0,
         postprocess_ms = 0, total_ms = 0;
  StageTiming& operator+=(const StageTiming& o);
};

/// One environment's result.
struct PolicyOutput {
  /// actions [H_a, 7] float, un-normalised (robot units).
  at::Tensor actions;
  /// Cue Gate probability q (0 when the variant has no memory and therefore no gate).
  double completion = 0.0;
  StageTiming timing;
};

/// What the Cue Gate read in one call, so that the gate can be refined on closed-loop rollouts
/// (train/gate_refine.h). Undefined tensors when the variant has no memory.
struct GateInputs {
  /// vis [B, d_vis] pooled backbone features.
  at::Tensor vis;
  /// memory [B, K, d] G and memory_mask [B, K] bool (true = valid token).
  at::Tensor memory, memory_mask;
  /// lang [B, d_lang] pooled instruction encoding.
  at::Tensor lang;
};

/// B environments' results.
struct BatchPolicyOutput {
  /// actions [B, H_a, 7] float, un-normalised.
  at::Tensor actions;
  /// completion [B] float (q per environment).
  at::Tensor completion;
  /// The gate's inputs of this call (inference tensors: clone them outside InferenceMode to train on them).
  GateInputs gate_inputs;
  StageTiming timing;
};

/// [policy] section plus the gate threshold: how the runtime drives the model.
struct PolicyConfig {
  /// Replan every n executed actions (1 ≤ n ≤ H_a).
  int64_t replan_every = 4;
  /// Episode step limit t_max (the evaluator may pass the task's own horizon instead).
  int64_t max_steps = 400;
  /// Stop threshold τ on q (cue_gate.tau).
  double tau = 0.5;
  /// The backbone's context holds every frame_stride-th observed frame (the newest always included).
  int64_t frame_stride = 1;
  /// Base seed of the action sampler's and feature extractor's noise (each call derives its own from it and
  /// the call count, so an episode replays exactly after reset()).
  uint64_t seed = 0;
  /// Threads a batched call splits its environments over, by rows, on the CPU (core/row_workers.h): the frame
  /// encoder, the context latents, the backbone and the action decoder. 0: core::default_row_threads(); 1: every
  /// row on the caller's thread. Any count gives each row the same result to float round-off (tested).
  int64_t batch_threads = 0;
  /// Reads policy.replan_every, policy.max_steps, policy.frame_stride, policy.batch_threads, cue_gate.tau,
  /// run.seed; validates against the action horizon H_a.
  static PolicyConfig from(const core::Config& cfg, int64_t horizon);
};

/// Records the trained instruction vocabulary in a config (policy.instructions), so that checkpoints written
/// with this config make Policy::load reject any other instruction. Stage 2 calls it before training.
void set_instructions(core::Config& cfg, const std::vector<std::string>& instructions);

class Policy {
 public:
  Policy(PolicyConfig config, PolicyModel model, PolicyProcessor processor);

  /// Builds a freshly initialised policy from a preset (tests, benchmarks); the processor gets identity
  /// statistics and the given vocabulary.
  static Policy from_config(const core::Config& cfg, std::vector<std::string> instructions);
  /// Loads a Stage 2 checkpoint (core::save_checkpoint of a PolicyModel): config, weights, the normalizer's
  /// statistics and the vocabulary policy.instructions (empty vocabulary: any instruction is accepted).
  /// `runtime_overrides` ("key=value", as core::Config::set takes) change how the loaded policy is driven, not
  /// what it computes: only policy.replan_every, policy.max_steps, policy.batch_threads, cue_gate.tau,
  /// recap.shuffle_history (the shuffled-memory control) and run.device (where it runs, the CPU unless given: the
  /// device the checkpoint was trained on does not matter) are accepted; any other key throws mvam::Error. Inputs and outputs stay CPU
  /// tensors whatever the device.
  static Policy load(const std::string& checkpoint_path, const std::vector<std::string>& runtime_overrides = {});
  /// Writes model weights + processor state + config as a checkpoint that load() reads.
  void save(const std::string& path) const;

  /// Starts new episodes for `batch` environments: clears the streaming memory and the call counter.
  void reset(int64_t batch = 1);
  /// Stops computing for the environments whose episodes have ended: later calls take observations (and return
  /// outputs) for `rows` only, in this order, where `rows` lists indices among the reset(batch) environments
  /// (strictly increasing, a subset of the rows still kept). Each kept row computes what it would have computed in
  /// the whole batch: its noise draws are its rows of the whole batch's draws, and the streaming memory keeps the
  /// whole batch's shape (the ended rows' slots get zeros), so the shuffled-memory control permutes as before.
  void keep_rows(const std::vector<int64_t>& rows);
  /// The reset(batch) indices of the rows still computed (0 .. batch − 1 after reset()).
  const std::vector<int64_t>& kept_rows() const { return rows_; }
  /// One environment (requires reset(1)).
  PolicyOutput infer(const PolicyObservation& observation, const std::string& instruction);
  /// B environments in lockstep (requires reset(B)); observations[b] and instructions[b] belong to env b.
  BatchPolicyOutput infer_batch(const std::vector<PolicyObservation>& observations,
                                const std::vector<std::string>& instructions);
  /// Plans for several single-environment policies over one shared model in one batched call (the policy
  /// server's batching across connections): policies[i], each reset(1) and each its own episode, gets
  /// observations[i] and instructions[i]. Every row keeps its own memory, context frames, call counter and noise
  /// draws, so row i equals what policies[i]->infer() alone would return (to float round-off; tested).
  /// Preprocessing, the frame encoder, the memory and the context latents run per row; the backbone, the action
  /// decoder and the gate once for all rows (their time is reported in every row's timing). Throws mvam::Error
  /// when the policies do not share one model or one of them was reset for more than one environment.
  static std::vector<PolicyOutput> infer_rows(const std::vector<Policy*>& policies,
                                              const std::vector<PolicyObservation>& observations,
                                              const std::vector<std::string>& instructions);
  /// Appends the current frames to the memory without planning (steps between replans).
  StageTiming observe_batch(const std::vector<PolicyObservation>& observations,
                            const std::vector<std::string>& instructions);

  /// Rows computed per call: reset()'s batch, fewer after keep_rows().
  int64_t batch_size() const { return batch_; }
  int64_t horizon() const;
  /// Control steps observed since reset().
  int64_t steps_seen() const;
  const PolicyConfig& config() const { return config_; }
  /// Changes PolicyConfig::batch_threads (0: the default) for the calls that follow.
  void set_batch_threads(int64_t threads);
  /// Threads a batched call uses now (1 off the CPU).
  int batch_threads() const { return workers_->threads(); }
  PolicyModel& model() { return model_; }
  const PolicyProcessor& processor() const { return processor_; }

 private:
  struct Prepared;
  /// One call's model inputs for this policy's rows and the seeds of its noise draws.
  struct CallInputs {
    PolicyBatch batch;
    uint64_t feature_seed = 0, action_seed = 0;
  };
  /// What the model computes from a batch: normalised actions [B, H_a, 7], completion [B], the gate's inputs.
  struct Planned {
    at::Tensor actions, completion;
    GateInputs gate_inputs;
  };
  CallInputs call_inputs(const std::vector<PolicyObservation>& observations,
                         const std::vector<std::string>& instructions, StageTiming& timing);
  Planned plan(const PolicyBatch& batch, const at::Tensor& feature_noise, const at::Tensor& action_noise,
               StageTiming& timing);
  /// Un-normalises this policy's actions and counts the call.
  at::Tensor finish_call(const at::Tensor& normalised, StageTiming& timing);
  backbone::TextEncoding encode_text(const std::vector<std::string>& instructions);
  Prepared prepare(const std::vector<PolicyObservation>& observations, const std::vector<std::string>& instructions,
                   StageTiming& timing);
  /// The kept rows of a tensor over reset()'s rows [episodes_, ...] → [batch_, ...].
  at::Tensor kept(const at::Tensor& whole) const;
  /// Gives the recent frames at these indices their autoencoder latents (one batch for those without).
  void encode_context_latents(const std::vector<int64_t>& frames);
  /// fn(begin, end) over row ranges of [0, rows) on the batch threads, the parts' results concatenated by rows.
  template <class Fn>
  auto by_rows(int64_t rows, const Fn& fn);

  PolicyConfig config_;
  PolicyModel model_;
  PolicyProcessor processor_;
  std::unique_ptr<PolicyEpisodeState> state_;
  std::map<std::string, backbone::TextEncoding> text_cache_;
  int64_t batch_ = 0;     // rows computed per call (rows_.size())
  int64_t episodes_ = 0;  // the batch of reset(): the streaming memory's rows and the noise draws' rows
  std::vector<int64_t> rows_;
  at::Tensor rows_index_;  // rows_ as an int64 tensor on the model's device, once keep_rows() dropped some
  int64_t calls_ = 0;
  std::string config_toml_;
  std::shared_ptr<core::RowWorkers> workers_;  // shared by copies of this policy (infer_rows)
};

}  // namespace mvam::policy
