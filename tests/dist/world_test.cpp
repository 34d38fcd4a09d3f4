// dist::World: torchrun's environment read strictly, each bad variable named.
#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

#include "memoryvam/core/error.h"
#include "memoryvam/dist/world.h"

namespace mvam::dist {
namespace {

/// Sets torchrun's variables for one test and clears them after.
class WorldEnv : public ::testing::Test {
 protected:
  void TearDown() override {
    for (const char* v : {"RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"}) ::unsetenv(v);
  }
  static void set(const char* name, const char* value) { ::setenv(name, value, 1); }
  static std::string error_of_from_env() {
    try {
      World::from_env();
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  }
};

TEST_F(WorldEnv, NoVariablesIsAWorldOfOne) {
  const World w = World::from_env();
  EXPECT_EQ(w.size, 1);
  EXPECT_EQ(w.rank, 0);
  EXPECT_FALSE(w.distributed());
  EXPECT_TRUE(w.is_writer());
}

TEST_F(WorldEnv, TorchrunsVariablesAreRead) {
  set("RANK", "3");
  set("WORLD_SIZE", "4");
  set("LOCAL_RANK", "1");
  set("MASTER_ADDR", "10.0.0.2");
  set("MASTER_PORT", "29611");
  const World w = World::from_env();
  EXPECT_EQ(w.rank, 3);
  EXPECT_EQ(w.size, 4);
  EXPECT_EQ(w.local_rank, 1);
  EXPECT_EQ(w.master_addr, "10.0.0.2");
  EXPECT_EQ(w.master_port, 29611);
  EXPECT_TRUE(w.distributed());
  EXPECT_FALSE(w.is_writer());
}

TEST_F(WorldEnv, HalfAWorldOrABadValueIsRefusedByName) {
  set("RANK", "0");
  EXPECT_NE(error_of_from_env().find("WORLD_SIZE"), std::string::npos);
  set("WORLD_SIZE", "two");
  EXPECT_NE(error_of_from_env().find("WORLD_SIZE=\"two\""), std::string::npos);
  set("WORLD_SIZE", "2");
  EXPECT_NE(error_of_from_env().find("MASTER_PORT"), std::string::npos);  // a world of 2 must say where to meet
  set("MASTER_PORT", "70000");
  EXPECT_NE(error_of_from_env().find("MASTER_PORT=\"70000\""), std::string::npos);
  set("MASTER_PORT", "29500");
  set("RANK", "2");
  EXPECT_NE(error_of_from_env().find("RANK=\"2\""), std::string::npos);
  set("RANK", "-1");
  EXPECT_NE(error_of_from_env().find("RANK=\"-1\""), std::string::npos);
  set("RANK", "1");
  EXPECT_EQ(error_of_from_env(), "");
}

}  // namespace
}  // namespace mvam::dist
