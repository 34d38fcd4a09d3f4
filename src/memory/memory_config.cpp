#include "memoryvam/memory/memory_config.h"

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/memory/cue_gate.h"
#include "memoryvam/memory/recap_compressor.h"
#include "memoryvam/memory/recon_decoder.h"

namespace mvam::memory {

namespace {

void require_positive(int64_t v, const std::string& key) {
  if (v <= 0) throw Error(key + " = " + std::to_string(v) + ": must be positive");
}

int64_t count(const torch::nn::Module& m) {
  int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

}  // namespace

OverflowPolicy parse_overflow_policy(const std::string& name, const std::string& what) {
  if (name == "keep_first_recent") return OverflowPolicy::kKeepFirstRecent;
  if (name == "uniform") return OverflowPolicy::kUniform;
  throw Error(what + " = '" + name + "': use \"keep_first_recent\" or \"uniform\"");
}

std::string to_string(OverflowPolicy policy) {
  return policy == OverflowPolicy::kUniform ? "uniform" : "keep_first_recent";
}

MemoryVariant parse_memory_variant(const std::string& name) {
  if (name == "none") return MemoryVariant::kNone;
  if (name == "pathway1") return MemoryVariant::kPathway1;
  if (name == "pathway2") return MemoryVariant::kPathway2;
  if (name == "full") return MemoryVariant::kFull;
  throw Error("run.variant = '" + name + "': use \"none\", \"pathway1\", \"pathway2\" or \"full\"");
}

std::string to_string(MemoryVariant variant) {
  switch (variant) {
    case MemoryVariant::kNone: return "none";
    case MemoryVariant::kPathway1: return "pathway1";
    case MemoryVariant::kPathway2: return "pathway2";
    default: return "full";
  }
}

void HistoryOptions::validate() const {
  require_positive(d_clip(), "history.d_clip");
  require_positive(tokens_per_frame(), "history.tokens_per_frame");
  // One slot is reserved for the first frame under kKeepFirstRecent, so a cap needs at least two.
  if (t_hist() < 2) throw Error("history.t_hist = " + std::to_string(t_hist()) + ": must be at least 2");
  if (t_max() < 2) throw Error("history.t_max = " + std::to_string(t_max()) + ": must be at least 2");
  if (!(sigma_clip() >= 0.0)) throw Error("history.sigma_clip must be >= 0");
  if (!(time_stretch_max() >= 1.0)) throw Error("history.time_stretch_max must be >= 1 (1 = off)");
}

void RecapOptions::validate() const {
  require_positive(d_clip(), "recap.d_clip (history.d_clip)");
  require_positive(tokens_per_frame(), "recap.tokens_per_frame (history.tokens_per_frame)");
  require_positive(t_hist(), "recap.t_hist (history.t_hist)");
  require_positive(num_queries(), "recap.num_queries");
  require_positive(dim(), "recap.dim");
  require_positive(num_layers(), "recap.num_layers");
  require_positive(num_heads(), "recap.num_heads");
  require_positive(head_dim(), "recap.head_dim");
  require_positive(ffn_mult(), "recap.ffn_mult");
  if (temporal_pe() != "sinusoidal" && temporal_pe() != "learned")
    throw Error("recap.temporal_pe = '" + temporal_pe() + "': use \"sinusoidal\" or \"learned\"");
  // The sinusoidal encoding splits d into cos/sin halves.
  if (temporal_pe() == "sinusoidal" && dim() % 2 != 0)
    throw Error("recap.dim = " + std::to_string(dim()) + ": must be even for temporal_pe = \"sinusoidal\"");
}

void ReconOptions::validate() const {
  require_positive(d_clip(), "recon.d_clip (history.d_clip)");
  require_positive(dim(), "recon.dim (recap.dim)");
  require_positive(num_heads(), "recon.num_heads");
  require_positive(head_dim(), "recon.head_dim");
  require_positive(ffn_mult(), "recon.ffn_mult");
  if (!(lambda() >= 0.0)) throw Error("recon.lambda must be >= 0");
  if (ahead() < 0) throw Error("recon.ahead = " + std::to_string(ahead()) + ": must be >= 0 frames (0: off)");
  if (!(ahead_lambda() >= 0.0)) throw Error("recon.ahead_lambda must be >= 0");
}

void CueGateOptions::validate() const {
  require_positive(d_vis(), "cue_gate.d_vis");
  require_positive(d_mem(), "cue_gate.d_mem (recap.dim)");
  require_positive(d_lang(), "cue_gate.d_lang");
  require_positive(d_gate(), "cue_gate.d_gate");
  require_positive(w_eos(), "cue_gate.w_eos");
  if (!(m_eos() >= 1.0)) throw Error("cue_gate.m_eos must be >= 1 (it up-weights positives)");
  if (!(tau() > 0.0 && tau() < 1.0)) throw Error("cue_gate.tau must lie in (0, 1)");
  if (!(lambda() >= 0.0)) throw Error("cue_gate.lambda must be >= 0");
}

void MemoryConfig::validate() const {
  history.validate();
  recap.validate();
  recon.validate();
  gate.validate();
  // The shared widths must agree across sections.
  if (recap.d_clip() != history.d_clip() || recon.d_clip() != history.d_clip())
    throw Error("memory config: recap/recon d_clip must equal history.d_clip");
  if (recon.dim() != recap.dim() || gate.d_mem() != recap.dim())
    throw Error("memory config: recon.dim and cue_gate.d_mem must equal recap.dim");
  if (recap.tokens_per_frame() != history.tokens_per_frame() || recap.t_hist() != history.t_hist())
    throw Error("memory config: recap.tokens_per_frame/t_hist must equal the history section's");
}

int64_t backbone_memory_size(const core::Config& cfg, const std::string& backbone, const std::string& key,
                             int64_t fallback) {
  if (backbone != "unet" && backbone != "dit")
    throw Error("run.backbone must be \"unet\" or \"dit\", got \"" + backbone + "\"");
  // The keys a [memory.<backbone>] table may replace, under their short names there.
  std::string leaf;
  if (key == "recap.num_queries") leaf = "num_queries";
  else if (key == "recap.dim") leaf = "dim";
  else if (key == "cue_gate.d_vis") leaf = "d_vis";
  else throw Error("backbone_memory_size: '" + key + "' is not a per-backbone memory size");
  const std::string own = "memory." + backbone + "." + leaf;
  const std::string used = cfg.has(own) ? own : key;
  const int64_t v = cfg.get_or<int64_t>(used, fallback);
  require_positive(v, used);
  return v;
}

MemoryConfig MemoryConfig::from(const core::Config& cfg) {
  MemoryConfig m;
  const std::string backbone = cfg.get_or<std::string>("run.backbone", "unet");
  m.variant = parse_memory_variant(cfg.get_or<std::string>("run.variant", "full"));

  auto& h = m.history;
  h.d_clip(cfg.get_or<int64_t>("history.d_clip", h.d_clip()))
      .t_hist(cfg.get_or<int64_t>("history.t_hist", h.t_hist()))
      .t_max(cfg.get_or<int64_t>("history.t_max", h.t_max()))
      .sigma_clip(cfg.get_or<double>("history.sigma_clip", h.sigma_clip()))
      .time_stretch_max(cfg.get_or<double>("history.time_stretch_max", h.time_stretch_max()))
      .tokens_per_frame(cfg.get_or<int64_t>("history.tokens_per_frame", h.tokens_per_frame()))
      .overflow(parse_overflow_policy(cfg.get_or<std::string>("history.overflow", "keep_first_recent")));

  auto& r = m.recap;
  r.d_clip(h.d_clip())
      .tokens_per_frame(h.tokens_per_frame())
      .t_hist(h.t_hist())
      .num_queries(backbone_memory_size(cfg, backbone, "recap.num_queries", r.num_queries()))
      .dim(backbone_memory_size(cfg, backbone, "recap.dim", r.dim()))
      .num_layers(cfg.get_or<int64_t>("recap.num_layers", r.num_layers()))
      .num_heads(cfg.get_or<int64_t>("recap.num_heads", r.num_heads()))
      .head_dim(cfg.get_or<int64_t>("recap.head_dim", r.head_dim()))
      .ffn_mult(cfg.get_or<int64_t>("recap.ffn_mult", r.ffn_mult()))
      .temporal_pe(cfg.get_or<std::string>("recap.temporal_pe", r.temporal_pe()))
      .shuffle_history(cfg.get_or<bool>("recap.shuffle_history", r.shuffle_history()))
      .standardize_input(cfg.get_or<bool>("recap.standardize_input", r.standardize_input()))
      .change_sum(cfg.get_or<bool>("recap.change_sum", r.change_sum()));

  auto& c = m.recon;
  c.d_clip(h.d_clip())
      .dim(r.dim())
      .num_heads(cfg.get_or<int64_t>("recon.num_heads", c.num_heads()))
      .head_dim(cfg.get_or<int64_t>("recon.head_dim", c.head_dim()))
      .ffn_mult(cfg.get_or<int64_t>("recon.ffn_mult", c.ffn_mult()))
      .lambda(cfg.get_or<double>("recon.lambda", c.lambda()))
      .ahead(cfg.get_or<int64_t>("recon.ahead", c.ahead()))
      .ahead_lambda(cfg.get_or<double>("recon.ahead_lambda", c.ahead_lambda()));

  auto& g = m.gate;
  g.d_mem(r.dim())
      .d_vis(backbone_memory_size(cfg, backbone, "cue_gate.d_vis", g.d_vis()))
      .d_lang(cfg.get_or<int64_t>("cue_gate.d_lang", g.d_lang()))
      .d_gate(cfg.get_or<int64_t>("cue_gate.d_gate", g.d_gate()))
      .w_eos(cfg.get_or<int64_t>("cue_gate.w_eos", g.w_eos()))
      .m_eos(cfg.get_or<double>("cue_gate.m_eos", g.m_eos()))
      .tau(cfg.get_or<double>("cue_gate.tau", g.tau()))
      .lambda(cfg.get_or<double>("cue_gate.lambda", g.lambda()));

  m.validate();
  return m;
}

std::vector<std::pair<std::string, int64_t>> parameter_counts(const MemoryConfig& config) {
  config.validate();
  // Count on freshly built modules so the figures follow the code, not a formula.
  RecapCompressor recap(config.recap);
  ReconDecoder recon(config.recon);
  CueGate gate(config.gate);
  return {{"memory.recap", count(*recap)}, {"memory.recon", count(*recon)}, {"memory.cue_gate", count(*gate)}};
}

}  // namespace mvam::memory
