#pragma once
// Validated configuration of the memory module, built from the [history], [recap], [recon], [cue_gate] and
// [run] sections of a preset.
//
//   auto mc = mvam::memory::MemoryConfig::from(mvam::core::Config::load_preset("paper"));
//   if (mc.enabled()) { mvam::memory::RecapCompressor recap(mc.recap); ... }
//
// The no-memory switch: `run.variant` ("none", "pathway1", "pathway2", "full") becomes `MemoryConfig::variant`;
// `enabled()` is false for "none", `in_backbone()` (Pathway 1: video backbone cross-attention) is true for
// "pathway1" and "full", `in_policy()` (Pathway 2: action decoder) for "pathway2" and "full". Callers that
// have no memory to inject use `RecapOutput::none(...)`, whose mask is all false.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <torch/arg.h>

#include "memoryvam/core/config.h"

namespace mvam::memory {

/// What the history cache does once it holds its cap of frames (HistoryOptions::t_hist at inference,
/// t_max in training batches).
enum class OverflowPolicy {
  /// Keep the episode's first frame (the initial scene layout) and the cap−1 most recent frames.
  /// Streaming-friendly: one slot is overwritten per step, no cached keys/values are recomputed.
  kKeepFirstRecent,
  /// Keep cap frames spread uniformly over the whole episode (first and last always kept).
  kUniform,
};

/// Parses "keep_first_recent" / "uniform"; throws mvam::Error naming `what` otherwise.
OverflowPolicy parse_overflow_policy(const std::string& name, const std::string& what = "history.overflow");
std::string to_string(OverflowPolicy policy);

/// Which pathways receive the memory tokens G (paper's ablation variants).
enum class MemoryVariant { kNone, kPathway1, kPathway2, kFull };
MemoryVariant parse_memory_variant(const std::string& name);
std::string to_string(MemoryVariant variant);

/// [history]: per-frame embeddings and the cache that holds them.
struct HistoryOptions {
  /// Per-frame embedding width D_clip (CLIP ViT-B/32: 512).
  TORCH_ARG(int64_t, d_clip) = 512;
  /// Inference cap on cached frames T_hist.
  TORCH_ARG(int64_t, t_hist) = 600;
  /// Training pad/truncate length T_max.
  TORCH_ARG(int64_t, t_max) = 400;
  /// Std of the Gaussian embedding noise added to valid entries during training only (σ_clip).
  TORCH_ARG(double, sigma_clip) = 0.1;
  /// Visual tokens per frame P (1: one global embedding per frame).
  TORCH_ARG(int64_t, tokens_per_frame) = 1;
  TORCH_ARG(OverflowPolicy, overflow) = OverflowPolicy::kKeepFirstRecent;
  /// Training only: each window's history is replayed at a random slowdown s ∈ [1, time_stretch_max] (every frame
  /// repeated about s times, stretch_history), so elapsed time stops telling how far the task has come. 1 = off
  /// (the paper).
  TORCH_ARG(double, time_stretch_max) = 1.0;

 public:  // TORCH_ARG leaves the access private
  /// Throws mvam::Error unless every size is positive, t_hist ≥ 2, t_max ≥ 2, sigma_clip ≥ 0 and
  /// time_stretch_max ≥ 1.
  void validate() const;
};

/// [recap]: the Recap Compressor (Flamingo/Perceiver resampler).
struct RecapOptions {
  /// Input width (history.d_clip).
  TORCH_ARG(int64_t, d_clip) = 512;
  /// Visual tokens per frame P (history.tokens_per_frame): rows of the visual-token positional encoding.
  TORCH_ARG(int64_t, tokens_per_frame) = 1;
  /// Largest frame index + 1 the learned temporal encoding covers (history.t_hist).
  TORCH_ARG(int64_t, t_hist) = 600;
  /// K learned queries.
  TORCH_ARG(int64_t, num_queries) = 16;
  /// Latent width d.
  TORCH_ARG(int64_t, dim) = 384;
  /// L Perceiver blocks.
  TORCH_ARG(int64_t, num_layers) = 4;
  TORCH_ARG(int64_t, num_heads) = 8;
  TORCH_ARG(int64_t, head_dim) = 64;
  /// FFN hidden width = ffn_mult · d.
  TORCH_ARG(int64_t, ffn_mult) = 4;
  /// "sinusoidal" (parameter-free, any frame index) or "learned" (a [t_hist, d] table; frame index < t_hist).
  TORCH_ARG(std::string, temporal_pe) = "sinusoidal";
  /// Shuffled-memory control: permute the valid history (embeddings move, slots keep their frame index)
  /// before compression.
  TORCH_ARG(bool, shuffle_history) = false;
  /// Standardise each input dimension with the training set's statistics, (x − mean) / std, before the input
  /// projection; σ_clip then counts in those units. Not in the paper: the built-in frame encoder's embeddings are
  /// one common vector plus differences far smaller than σ_clip (docs/results.md), which standardising undoes.
  TORCH_ARG(bool, standardize_input) = false;
  /// Adds an un-normalised sum of the history's frame-to-frame changes to the learned queries before the first
  /// block (RecapCompressor::change_summary). Not in the paper: softmax attention averages the history, so a
  /// count of repeated events (bowl ×3) is visible to it only through the clock (docs/results.md, "A readout
  /// that can sum"); a sum of changes counts them at any rhythm, and a still scene adds nothing to it.
  TORCH_ARG(bool, change_sum) = false;

 public:
  void validate() const;
};

/// [recon]: the delta-reconstruction decoder (its width is recap.dim, its input/output width d_clip).
struct ReconOptions {
  TORCH_ARG(int64_t, d_clip) = 512;
  /// Width of G (recap.dim).
  TORCH_ARG(int64_t, dim) = 384;
  TORCH_ARG(int64_t, num_heads) = 8;
  TORCH_ARG(int64_t, head_dim) = 64;
  TORCH_ARG(int64_t, ffn_mult) = 4;
  /// λ_recon, the loss weight in Stage 1.
  TORCH_ARG(double, lambda) = 1.0;
  /// K > 0 adds a second decoder of the same shape, trained in Stage 1 to predict the change K frames past the
  /// history, x_{t+K} − x_t (x_t its last frame), with weight ahead_lambda: a delta reconstruction of the future
  /// rather than the past (not in the paper; docs/memory.md). 0: off, the paper's losses only.
  TORCH_ARG(int64_t, ahead) = 0;
  TORCH_ARG(double, ahead_lambda) = 1.0;

 public:
  void validate() const;
};

/// [cue_gate]: the Cue Gate q(F_vis, G, ℓ) (paper Appendix A.4).
struct CueGateOptions {
  TORCH_ARG(int64_t, d_vis) = 1280;
  /// Width of G (recap.dim).
  TORCH_ARG(int64_t, d_mem) = 384;
  TORCH_ARG(int64_t, d_lang) = 1024;
  TORCH_ARG(int64_t, d_gate) = 256;
  /// Number of final frames of each episode labelled positive.
  TORCH_ARG(int64_t, w_eos) = 10;
  /// Weight of positive frames in the BCE loss (weighting, equivalent to re-sampling positives m_eos times).
  TORCH_ARG(double, m_eos) = 5.0;
  /// Stop threshold on q.
  TORCH_ARG(double, tau) = 0.5;
  /// λ_eos, the loss weight in Stage 1.
  TORCH_ARG(double, lambda) = 0.1;

 public:
  void validate() const;
};

struct MemoryConfig {
  HistoryOptions history;
  RecapOptions recap;
  ReconOptions recon;
  CueGateOptions gate;
  MemoryVariant variant = MemoryVariant::kFull;

  /// False for run.variant = "none": no component of the memory module is built or called.
  bool enabled() const { return variant != MemoryVariant::kNone; }
  /// Pathway 1 (video backbone) receives G.
  bool in_backbone() const { return variant == MemoryVariant::kPathway1 || variant == MemoryVariant::kFull; }
  /// Pathway 2 (action decoder) receives G.
  bool in_policy() const { return variant == MemoryVariant::kPathway2 || variant == MemoryVariant::kFull; }

  /// Reads the sections of `cfg` (missing optional keys take the defaults above), fills the widths shared
  /// between sections (recap.d_clip = history.d_clip, recon.dim = gate.d_mem = recap.dim) and validates.
  /// K, d and d_vis are run.backbone's (backbone_memory_size: a [memory.<backbone>] table wins).
  static MemoryConfig from(const core::Config& cfg);
  void validate() const;
};

/// The memory sizes that depend on the backbone: the paper's UNet reads K = 16 tokens of width d = 384 and pools
/// 1280-wide features, its DiT K = 32 tokens of d = 1024 and 2048-wide features. A preset keeps the first set in
/// [recap] / [cue_gate] and may override it per backbone in a [memory.unet] or [memory.dit] table:
///
///   [memory.dit]        # with run.backbone = "dit" (the DiT's options read the same values)
///   num_queries = 32    # replaces recap.num_queries (K)
///   dim = 1024          # replaces recap.dim (d)
///   d_vis = 2048        # replaces cue_gate.d_vis
///
/// Returns the value for `backbone` ("unet" or "dit") of `key`, one of "recap.num_queries", "recap.dim",
/// "cue_gate.d_vis": memory.<backbone>.<leaf> when the preset has it, else `key` itself, else `fallback`. Throws
/// mvam::Error for another key, another backbone or a value that is not positive.
int64_t backbone_memory_size(const core::Config& cfg, const std::string& backbone, const std::string& key,
                             int64_t fallback);

/// Parameters per memory component ("memory.recap", "memory.recon", "memory.cue_gate"), counted on freshly
/// built modules. Used by `memoryvam info`.
std::vector<std::pair<std::string, int64_t>> parameter_counts(const MemoryConfig& config);

}  // namespace mvam::memory
