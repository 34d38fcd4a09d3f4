#include "memoryvam/policy/batch_rows.h"

#include <torch/torch.h>

namespace mvam::policy {

at::Tensor gather_rows(const at::Tensor& whole, const at::Tensor& index) {
  return whole.index_select(0, index.to(whole.device()));
}

at::Tensor scatter_rows(const at::Tensor& rows, const at::Tensor& index, int64_t whole_rows) {
  if (!rows.defined()) return rows;
  std::vector<int64_t> shape = rows.sizes().vec();
  shape[0] = whole_rows;
  return torch::zeros(shape, rows.options()).index_copy_(0, index.to(rows.device()), rows);
}

}  // namespace mvam::policy
