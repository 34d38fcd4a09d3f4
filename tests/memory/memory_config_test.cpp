// MemoryConfig: presets, validation, the no-memory switch, parameter counts against a hand count.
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
                          "cue_gate.tau=1.5", "recon.head_dim=0", "history.sigma_clip=-0.1"}) {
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

TEST(MemoryConfig, LearnedTemporalEncodingAddsTable) {
  auto cfg = core::Config::load_preset("paper");
  cfg.set("recap.temporal_pe=\"learned\"", /*allow_new=*/true);
  const auto counts = parameter_counts(MemoryConfig::from(cfg));
  EXPECT_EQ(counts[0].second, 8085504 + 600 * 384);
}

}  // namespace
}  // namespace mvam::memory
