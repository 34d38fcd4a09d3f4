#include "memoryvam/core/config.h"

#include <fstream>

#include "memoryvam/core/error.h"
#include "support/fixture.h"
#include "support/error_of.h"

using mvam::test::error_of;

namespace {

using mvam::core::Config;

TEST(Config, LoadsEveryPreset) {
  for (const char* name : {"tiny", "small", "paper"}) {
    const Config c = Config::load_preset(name);
    EXPECT_GT(c.get<int64_t>("recap.dim"), 0) << name;
    EXPECT_EQ(c.name(), name);
  }
  EXPECT_EQ(Config::load_preset("paper").get<int64_t>("recap.num_queries"), 16);
}

TEST(Config, OverridesAreTypedAndChecked) {
  Config c = Config::load_preset("tiny");
  c.set("recap.num_layers=3");
  EXPECT_EQ(c.get<int64_t>("recap.num_layers"), 3);
  c.set("history.sigma_clip=0");  // an integer literal for a float key is fine
  EXPECT_DOUBLE_EQ(c.get<double>("history.sigma_clip"), 0.0);
  c.set("run.variant=pathway1");  // bare strings need no quotes
  EXPECT_EQ(c.get<std::string>("run.variant"), "pathway1");
  EXPECT_NE(error_of([&] { c.set("recap.num_layer=3"); }).find("no such key"), std::string::npos);
  EXPECT_NE(error_of([&] { c.set("recap.num_layers=two"); }).find("expected a integer"), std::string::npos);
  EXPECT_NE(error_of([&] { c.set("recap.num_layers"); }).find("key=value"), std::string::npos);
  c.set("extra.note=1", /*allow_new=*/true);
  EXPECT_EQ(c.get<int64_t>("extra.note"), 1);
}

TEST(Config, CopiesAreIndependent) {
  Config a = Config::load_preset("tiny");
  Config b = a;
  b.set("recap.dim=64");
  EXPECT_EQ(a.get<int64_t>("recap.dim"), 32);
  EXPECT_EQ(b.get<int64_t>("recap.dim"), 64);
}

TEST(Config, ErrorsNameTheKey) {
  const Config c = Config::load_preset("tiny");
  EXPECT_NE(error_of([&] { c.get<int64_t>("nope.key"); }).find("nope.key"), std::string::npos);
  EXPECT_NE(error_of([&] { c.get<std::string>("recap.dim"); }).find("must be a string"), std::string::npos);
  EXPECT_NE(error_of([] { Config::load_preset("huge"); }).find("unknown preset 'huge'"), std::string::npos);
  EXPECT_NE(error_of([] { Config::from_string("a = [", "x.toml"); }).find("x.toml:"), std::string::npos);
}

TEST(Config, ResolvedConfigRoundTrips) {
  mvam::test::TempDir dir;
  Config c = Config::load_preset("small");
  c.set("recap.num_layers=3");
  c.write(dir.file("config.toml"));
  const Config d = Config::load_preset(dir.file("config.toml"));
  EXPECT_EQ(d.get<int64_t>("recap.num_layers"), 3);
  EXPECT_EQ(d.get<std::string>("run.backbone"), c.get<std::string>("run.backbone"));
  EXPECT_EQ(d.to_toml().substr(d.to_toml().find('\n')), c.to_toml().substr(c.to_toml().find('\n')));
}

TEST(Config, PresetFilesAreCheckedAsStrictlyAsSet) {
  mvam::test::TempDir dir;
  const std::string path = dir.file("mine.toml");
  auto load_with = [&](const std::string& text) {
    std::ofstream(path) << text;
    return error_of([&] { Config::load_preset(path); });
  };
  EXPECT_EQ(load_with("[recap]\nnum_layers = 2\n[stage2]\nlr = 1\n"), "");  // an integer where a float goes is fine
  const std::string typo = load_with("[recap]\nnum_layer = 2\n");
  EXPECT_NE(typo.find("mine.toml: unknown key 'recap.num_layer'"), std::string::npos) << typo;
  EXPECT_NE(typo.find("did you mean 'recap.num_layers'?"), std::string::npos) << typo;
  EXPECT_NE(load_with("[nonsense]\nvalue = 1\n").find("unknown key 'nonsense.value'"), std::string::npos);
  EXPECT_NE(load_with("[recap]\nnum_layers = \"four\"\n").find("'recap.num_layers' is a string value; the built-in presets make it integer"),
            std::string::npos);
}

}  // namespace
