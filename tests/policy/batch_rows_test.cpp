// A batch's kept rows: gathered and scattered back through their index.
#include "memoryvam/policy/batch_rows.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace mvam::policy {
namespace {

TEST(BatchRows, ScatterPutsTheRowsBackWithZerosElsewhere) {
  const at::Tensor whole = torch::arange(5 * 3, torch::kFloat).reshape({5, 3}) + 1;
  const at::Tensor index = torch::tensor(std::vector<int64_t>{1, 4}, torch::kLong);
  const at::Tensor part = gather_rows(whole, index);
  ASSERT_EQ(part.sizes(), (std::vector<int64_t>{2, 3}));
  EXPECT_TRUE(torch::equal(part[0], whole[1]));
  EXPECT_TRUE(torch::equal(part[1], whole[4]));
  const at::Tensor back = scatter_rows(part, index, 5);
  ASSERT_EQ(back.sizes(), whole.sizes());
  for (int64_t r : {1, 4}) EXPECT_TRUE(torch::equal(back[r], whole[r])) << r;
  for (int64_t r : {0, 2, 3}) EXPECT_EQ(back[r].abs().sum().item<float>(), 0.0f) << r;
  EXPECT_FALSE(scatter_rows(at::Tensor(), index, 5).defined());
}

}  // namespace
}  // namespace mvam::policy
