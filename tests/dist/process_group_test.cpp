// dist::ProcessGroup and dist::DataParallel over real c10d Gloo groups of forked ranks on loopback.
#include <gtest/gtest.h>

#include <chrono>
#include <string>

#include <ATen/ATen.h>

#include "memoryvam/core/error.h"
#include "memoryvam/dist/data_parallel.h"
#include "memoryvam/dist/process_group.h"
#include "support/ranks.h"

namespace mvam::dist {
namespace {

using Codes = std::vector<int>;

GroupOptions quick() {
  GroupOptions o;
  o.timeout = std::chrono::seconds(30);
  return o;
}

TEST(DistProcessGroup, AllReduceSumsAndBarrierReturnsOnEveryRank) {
  const Codes codes = test::run_ranks(3, [](int rank, const World& w) {
    auto g = ProcessGroup::connect(w, quick());
    std::vector<at::Tensor> t{at::full({5}, static_cast<float>(rank + 1)), at::arange(3, at::kDouble) * rank};
    g->all_reduce_sum(t);
    g->barrier();
    const bool ok = at::equal(t[0], at::full({5}, 6.f)) && at::equal(t[1], at::arange(3, at::kDouble) * 3) &&
                    g->sum(at::ones({2})).equal(at::full({2}, 3.f)) && g->comm_seconds() > 0;
    return ok ? 0 : 10;
  });
  EXPECT_EQ(codes, (Codes{0, 0, 0}));
}

TEST(DistProcessGroup, ARankThatDiesMakesTheOthersFailWithANamedErrorInsteadOfHanging) {
  const Codes codes = test::run_ranks(2, [](int rank, const World& w) {
    auto g = ProcessGroup::connect(w, quick());
    g->barrier();
    if (rank == 1) ::_exit(7);  // dies between two collectives
    const auto t0 = std::chrono::steady_clock::now();
    try {
      g->sum(at::ones({4}));
    } catch (const Error& e) {
      const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const std::string m = e.what();
      const bool named = m.find("rank 0 of 2") != std::string::npos && m.find("another rank died") != std::string::npos;
      std::fprintf(stderr, "rank 0 after %.2f s: %s\n", waited, m.c_str());
      return named && waited < 30 ? 0 : 11;
    }
    return 12;  // the collective returned although its peer is gone
  });
  EXPECT_EQ(codes, (Codes{0, 7}));
}

TEST(DistProcessGroup, ARendezvousNobodyJoinsTimesOutWithTheAddress) {
  const Codes codes = test::run_ranks(1, [](int, const World& alone) {
    World w = alone;
    w.size = 2;  // rank 1 never comes
    GroupOptions o;
    o.timeout = std::chrono::seconds(2);
    try {
      ProcessGroup::connect(w, o);
    } catch (const Error& e) {
      std::fprintf(stderr, "%s\n", e.what());
      return std::string(e.what()).find("MASTER_ADDR") != std::string::npos ? 0 : 11;
    }
    return 12;
  });
  EXPECT_EQ(codes, (Codes{0}));
}

TEST(DistDataParallel, GradientsAreAveragedAndAMissingOneCountsAsZero) {
  const Codes codes = test::run_ranks(2, [](int rank, const World& w) {
    auto g = ProcessGroup::connect(w, quick());
    at::Tensor a = at::zeros({3}, at::requires_grad()), b = at::zeros({2, 2}, at::requires_grad()),
               c = at::zeros({1}, at::requires_grad());
    a.mutable_grad() = at::full({3}, rank == 0 ? 1.f : 3.f);
    if (rank == 0) b.mutable_grad() = at::full({2, 2}, 4.f);  // rank 1 has none for b; nobody has one for c
    DataParallel dp(g, {a, b, c}, /*bucket_bytes=*/12);       // a bucket per parameter
    dp.average_gradients();
    const bool ok = at::equal(a.grad(), at::full({3}, 2.f)) && at::equal(b.grad(), at::full({2, 2}, 2.f)) &&
                    !c.grad().defined();
    const auto m = dp.mean({static_cast<double>(rank), 10.0});
    const bool agreed = m[0] == 0.5 && m[1] == 10.0 && dp.any(rank == 1) && !dp.any(false);
    return ok && agreed ? 0 : 10;
  });
  EXPECT_EQ(codes, (Codes{0, 0}));
}

TEST(DistDataParallel, ReplicasThatDifferAreRefused) {
  const Codes codes = test::run_ranks(2, [](int rank, const World& w) {
    auto g = ProcessGroup::connect(w, quick());
    DataParallel dp(g, {});
    dp.check_same({at::ones({4})}, "weights");  // the same: passes
    try {
      dp.check_same({at::ones({4}) * (rank == 0 ? 1.0 : 1.0 + 1e-6)}, "weights");
    } catch (const Error& e) {
      return std::string(e.what()).find("different weights") != std::string::npos ? 0 : 11;
    }
    return 12;
  });
  EXPECT_EQ(codes, (Codes{0, 0}));
}

TEST(DistLauncher, FreePortsAreUsablePorts) {
  const int p = free_port();
  EXPECT_GT(p, 0);
  EXPECT_LT(p, 65536);
}

}  // namespace
}  // namespace mvam::dist
