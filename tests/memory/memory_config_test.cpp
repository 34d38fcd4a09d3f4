// MemoryConfig: presets, validation, the no-memory switch, parameter counts against a hand count.
#include <cstdio>

#include <gtest/gtest.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/memory/memory_config.h"

namespace mvam::memory {
namespace {

TEST(MemoryConfig, PaperPresetValues) {
  const auto mc = MemoryConfig::from(core::Config::load_preset("paper"));
  EXPECT_EQ(mc.history.d_clip(), 512);
  EXPECT_EQ(mc.history.t_hist(), 600);
  EXPECT_EQ(mc.history.t_max(), 400);
  EXPECT_DOUBLE_EQ(mc.history.sigma_clip(), 0.1);
  EXPECT_EQ(mc.history.overflow(), OverflowPolicy::kKeepFirstRecent);
  EXPECT_EQ(mc.recap.num_queries(), 16);
  EXPECT_EQ(mc.recap.dim(), 384);
  EXPECT_EQ(mc.recap.num_layers(), 4);
  EXPECT_EQ(mc.recap.num_heads(), 8);
  EXPECT_EQ(mc.recap.head_dim(), 64);
  EXPECT_EQ(mc.recap.ffn_mult(), 4);
  EXPECT_EQ(mc.recap.d_clip(), 512);
  EXPECT_EQ(mc.recon.dim(), 384);
  EXPECT_EQ(mc.gate.d_mem(), 384);
  EXPECT_EQ(mc.gate.d_vis(), 1280);
  EXPECT_EQ(mc.gate.d_lang(), 1024);
  EXPECT_EQ(mc.gate.d_gate(), 256);
  EXPECT_EQ(mc.gate.w_eos(), 10);
  EXPECT_DOUBLE_EQ(mc.gate.m_eos(), 5.0);
  EXPECT_TRUE(mc.enabled());
}

TEST(MemoryConfig, VariantSwitches) {
  auto cfg = core::Config::load_preset("tiny");
  struct Case { const char* v; bool enabled, backbone, policy; };
  for (const Case& c : {Case{"none", false, false, false}, Case{"pathway1", true, true, false},
                        Case{"pathway2", true, false, true}, Case{"full", true, true, true}}) {
    cfg.set(std::string("run.variant=\"") + c.v + "\"");
    const auto mc = MemoryConfig::from(cfg);
    EXPECT_EQ(mc.enabled(), c.enabled) << c.v;
    EXPECT_EQ(mc.in_backbone(), c.backbone) << c.v;
    EXPECT_EQ(mc.in_policy(), c.policy) << c.v;
  }
  cfg.set("run.variant=\"memoryless\"");
  EXPECT_THROW(MemoryConfig::from(cfg), Error);
}

TEST(MemoryConfig, RejectsBadValues) {
  for (const char* bad : {"recap.num_heads=0", "recap.dim=-4", "recap.dim=33", "recap.temporal_pe=\"rope\"",
                          "history.t_hist=1", "history.overflow=\"drop\"", "cue_gate.m_eos=0.5",
                          "cue_gate.tau=1.5", "recon.head_dim=0", "history.sigma_clip=-0.1", "recon.ahead=-1",
                          "recon.ahead_lambda=-0.5"}) {
    auto cfg = core::Config::load_preset("tiny");
    cfg.set(bad, /*allow_new=*/true);
    EXPECT_THROW(MemoryConfig::from(cfg), Error) << bad;
  }
}

// Hand count of the paper preset (d = 384, D_clip = 512, K = 16, L = 4, H·dh = 512, FFN 4d = 1536, P = 1).
TEST(MemoryConfig, ParameterCountsMatchHandCount) {
  const auto counts = parameter_counts(MemoryConfig::from(core::Config::load_preset("paper")));
  ASSERT_EQ(counts.size(), 3u);
  const int64_t d = 384, D = 512, K = 16, L = 4, inner = 512, f = 1536;
  // Recap: input_proj, latents, token_pe, per block (2 LayerNorms, bias-free q/k/v/out, FFN with LayerNorm),
  // final LayerNorm.
  const int64_t block = 2 * 2 * d + (3 * d * inner + inner * d) + (2 * d + d * f + f + f * d + d);
  const int64_t recap = (D * d + d) + K * d + d + L * block + 2 * d;
  EXPECT_EQ(block, 1970304);
  EXPECT_EQ(recap, 8085504);
  // Recon: in_proj, 3 LayerNorms, bias-free attention, FFN, out_proj.
  const int64_t recon = (D * d + d) + 3 * 2 * d + 4 * d * inner + (2 * d + d * f + f + f * d + d) + (d * D + D);
  EXPECT_EQ(recon, 2365184);
  // Gate: LayerNorm + Linear per stream, LayerNorm on the concatenation, two Linears.
  const int64_t g = 256;
  const int64_t gate = (2 * 1280 + 1280 * g + g) + (2 * d + d * g + g) + (2 * 1024 + 1024 * g + g) + 2 * 3 * g +
                       (3 * g * g + g) + (g + 1);
  EXPECT_EQ(gate, 892929);
  EXPECT_EQ(counts[0].first, "memory.recap");
  EXPECT_EQ(counts[0].second, recap);
  EXPECT_EQ(counts[1].first, "memory.recon");
  EXPECT_EQ(counts[1].second, recon);
  EXPECT_EQ(counts[2].first, "memory.cue_gate");
  EXPECT_EQ(counts[2].second, gate);
}

// The paper sizes the memory by backbone: UNet K = 16, d = 384, d_vis = 1280; DiT K = 32, d = 1024, d_vis = 2048
// ([memory.dit] in the paper preset). Counts on built modules, against the hand count of the test above.
TEST(MemoryConfig, PaperPresetSizesTheMemoryPerBackbone) {
  struct Case { const char* backbone; int64_t K, d, d_vis, recap, recon, gate; };
  const int64_t g = 256, D = 512, L = 4, inner = 512;
  auto gate_count = [&](int64_t d, int64_t d_vis) {
    return (2 * d_vis + d_vis * g + g) + (2 * d + d * g + g) + (2 * 1024 + 1024 * g + g) + 2 * 3 * g + (3 * g * g + g) +
           (g + 1);
  };
  auto recap_count = [&](int64_t K, int64_t d) {
    const int64_t f = 4 * d, block = 2 * 2 * d + 4 * d * inner + (2 * d + d * f + f + f * d + d);
    return (D * d + d) + K * d + d + L * block + 2 * d;
  };
  auto recon_count = [&](int64_t d) {
    const int64_t f = 4 * d;
    return (D * d + d) + 3 * 2 * d + 4 * d * inner + (2 * d + d * f + f + f * d + d) + (d * D + D);
  };
  for (const Case& c : {Case{"unet", 16, 384, 1280, 8085504, 2365184, 892929},
                        Case{"dit", 32, 1024, 2048, 42549248, 11549184, 0}}) {
    SCOPED_TRACE(c.backbone);
    auto cfg = core::Config::load_preset("paper");
    cfg.set(std::string("run.backbone=\"") + c.backbone + "\"");
    const auto mc = MemoryConfig::from(cfg);
    EXPECT_EQ(mc.recap.num_queries(), c.K);
    EXPECT_EQ(mc.recap.dim(), c.d);
    EXPECT_EQ(mc.recon.dim(), c.d);
    EXPECT_EQ(mc.gate.d_mem(), c.d);
    EXPECT_EQ(mc.gate.d_vis(), c.d_vis);
    const auto counts = parameter_counts(mc);
    EXPECT_EQ(counts[0].second, recap_count(c.K, c.d));
    EXPECT_EQ(counts[0].second, c.recap);  // docs/memory.md's figures
    EXPECT_EQ(counts[1].second, recon_count(c.d));
    EXPECT_EQ(counts[1].second, c.recon);
    EXPECT_EQ(counts[2].second, gate_count(c.d, c.d_vis));
    if (c.gate) EXPECT_EQ(counts[2].second, c.gate);
    // The table's own key is what a DiT run changes; [recap] stays the UNet's.
    EXPECT_EQ(backbone_memory_size(cfg, "unet", "recap.dim", 0), 384);
    EXPECT_EQ(backbone_memory_size(cfg, "dit", "recap.dim", 0), 1024);
  }
  std::printf("paper DiT memory: cue gate %lld\n", static_cast<long long>(gate_count(1024, 2048)));
  // A preset without the table sizes both backbones from [recap]; an override must stay positive.
  auto tiny = core::Config::load_preset("tiny");
  EXPECT_EQ(backbone_memory_size(tiny, "dit", "recap.dim", 0), tiny.get<int64_t>("recap.dim"));
  EXPECT_THROW(backbone_memory_size(tiny, "dit", "recap.num_layers", 0), Error);
  EXPECT_THROW(backbone_memory_size(tiny, "gan", "recap.dim", 0), Error);
  auto paper = core::Config::load_preset("paper");
  paper.set("run.backbone=\"dit\"");
  paper.set("memory.dit.num_queries=0");
  EXPECT_THROW(MemoryConfig::from(paper), Error);
  // An unknown key in the table is refused like any other unknown key.
  EXPECT_THROW(paper.set("memory.dit.heads=4"), Error);
}

TEST(MemoryConfig, LearnedTemporalEncodingAddsTable) {
  auto cfg = core::Config::load_preset("paper");
  cfg.set("recap.temporal_pe=\"learned\"", /*allow_new=*/true);
  const auto counts = parameter_counts(MemoryConfig::from(cfg));
  EXPECT_EQ(counts[0].second, 8085504 + 600 * 384);
}

}  // namespace
}  // namespace mvam::memory
