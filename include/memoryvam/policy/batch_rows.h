#pragma once
// Some rows of a batch, as Policy::keep_rows computes them and ActionChunker plans for them: a whole batch's
// tensor [N, ...] and its kept rows' [n, ...] convert through the rows' index [n] (int64).
//
//   at::Tensor part = mvam::policy::gather_rows(whole, index);        // [n, ...]
//   at::Tensor back = mvam::policy::scatter_rows(part, index, N);      // [N, ...], zeros in the other rows
#include <cstdint>

#include <ATen/core/Tensor.h>

namespace mvam::policy {

/// The rows `index` of `whole` [N, ...] → [n, ...].
at::Tensor gather_rows(const at::Tensor& whole, const at::Tensor& index);
/// `rows` [n, ...] at `index` in a zero tensor [whole_rows, ...]; an undefined tensor stays undefined.
at::Tensor scatter_rows(const at::Tensor& rows, const at::Tensor& index, int64_t whole_rows);

}  // namespace mvam::policy
