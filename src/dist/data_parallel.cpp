#include "memoryvam/dist/data_parallel.h"

#include <cmath>

#include <fmt/format.h>

#include "memoryvam/core/error.h"

namespace mvam::dist {

DataParallel::DataParallel(std::shared_ptr<ProcessGroup> group, std::vector<at::Tensor> parameters,
                           int64_t bucket_bytes)
    : group_(std::move(group)), params_(std::move(parameters)) {
  if (!group_) throw Error("DataParallel: no process group");
  // Buckets of consecutive parameters of one dtype and device: one all-reduce each.
  int64_t bytes = 0;
  for (size_t i = 0; i < params_.size(); ++i) {
    const at::Tensor& p = params_[i];
    const bool same_kind = !buckets_.empty() && !buckets_.back().empty() &&
                           params_[buckets_.back().front()].options().type_equal(p.options());
    if (buckets_.empty() || !same_kind || bytes + p.nbytes() > static_cast<size_t>(bucket_bytes)) {
      buckets_.emplace_back();
      bytes = 0;
    }
    buckets_.back().push_back(i);
    bytes += static_cast<int64_t>(p.nbytes());
  }
}

core::BatchShard DataParallel::shard() const {
  std::shared_ptr<ProcessGroup> g = group_;
  return {g->rank(), g->size(), [g](const at::Tensor& t) { return g->sum(t); }};
}

void DataParallel::average_gradients() {
  // Which parameters have a gradient on which ranks: the count per parameter.
  at::Tensor has = at::empty({static_cast<int64_t>(params_.size())}, at::kFloat);
  for (size_t i = 0; i < params_.size(); ++i) has[static_cast<int64_t>(i)] = params_[i].grad().defined() ? 1.f : 0.f;
  has = group_->sum(has);
  const auto* count = has.data_ptr<float>();
  const double inv = 1.0 / static_cast<double>(size());
  for (const auto& bucket : buckets_) {
    std::vector<at::Tensor> flat;
    std::vector<size_t> members;
    for (size_t i : bucket) {
      if (count[i] == 0.f) continue;  // no rank has a gradient for it
      at::Tensor& p = params_[i];
      if (!p.grad().defined()) p.mutable_grad() = at::zeros_like(p);
      members.push_back(i);
      flat.push_back(p.grad().reshape({-1}));
    }
    if (members.empty()) continue;
    std::vector<at::Tensor> buffer{at::cat(flat)};
    group_->all_reduce_sum(buffer);
    buffer[0].mul_(inv);
    int64_t offset = 0;
    for (size_t i : members) {
      at::Tensor g = params_[i].mutable_grad();
      const int64_t n = g.numel();
      g.copy_(buffer[0].narrow(0, offset, n).view_as(g));
      offset += n;
    }
  }
}

std::vector<double> DataParallel::mean(const std::vector<double>& values) {
  if (values.empty()) return values;
  at::Tensor t = at::tensor(values, at::kDouble);
  t = group_->sum(t) / static_cast<double>(size());
  return std::vector<double>(t.data_ptr<double>(), t.data_ptr<double>() + t.numel());
}

bool DataParallel::any(bool flag) {
  return group_->sum(at::tensor({flag ? 1.0 : 0.0}, at::kDouble)).item<double>() > 0.0;
}

void DataParallel::check_same(const std::vector<at::Tensor>& tensors, const std::string& what) {
  // Two checksums per rank (sum, and sum weighted by position); the ranks agree when the sums of c and c² over them
  // say every rank has the same c.
  double c1 = 0, c2 = 0;
  for (size_t i = 0; i < tensors.size(); ++i) {
    const at::Tensor x = tensors[i].detach().to(at::kDouble);
    const double s = x.sum().item<double>();
    c1 += s;
    c2 += s * static_cast<double>(i + 1) + x.abs().sum().item<double>();
  }
  const auto m = mean({c1, c1 * c1, c2, c2 * c2});
  auto spread = [](double mean, double mean_sq) { return std::sqrt(std::max(0.0, mean_sq - mean * mean)); };
  const double tol = 1e-9;
  if (spread(m[0], m[1]) > tol * (1 + std::abs(m[0])) || spread(m[2], m[3]) > tol * (1 + std::abs(m[2])))
    throw Error(fmt::format("rank {} of {}: the ranks hold different {}; start every rank from the same config, "
                            "seed and files",
                            rank(), size(), what));
}

}  // namespace mvam::dist
