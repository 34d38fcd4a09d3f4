#include "memoryvam/diffusion/edm.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::diffusion {

EdmPreconditioning::EdmPreconditioning(double sigma_data_) : sigma_data(sigma_data_) {
  if (!(sigma_data > 0)) throw Error("EdmPreconditioning: sigma_data must be positive, got " + std::to_string(sigma_data));
}

EdmCoefficients EdmPreconditioning::coefficients(const at::Tensor& sigma) const {
  check_dim(sigma, 1, "EDM sigma");
  const double sd2 = sigma_data * sigma_data;
  const at::Tensor s2 = sigma * sigma;
  const at::Tensor denom = torch::sqrt(s2 + sd2);
  return {sd2 / (s2 + sd2), sigma * sigma_data / denom, 1.0 / denom, torch::log(sigma) / 4.0};
}

at::Tensor EdmPreconditioning::loss_weight(const at::Tensor& sigma) const {
  check_dim(sigma, 1, "EDM sigma");
  const double sd2 = sigma_data * sigma_data;
  return (sigma * sigma + sd2) / (sigma * sigma * sd2);
}

at::Tensor expand_like(const at::Tensor& per_sample, const at::Tensor& like) {
  check_shape(per_sample, {like.size(0)}, "per-sample tensor");
  std::vector<int64_t> shape(like.dim(), 1);
  shape[0] = like.size(0);
  return per_sample.view(shape);
}

at::Tensor EdmPreconditioning::combine(const at::Tensor& x, const at::Tensor& network_out,
                                       const at::Tensor& sigma) const {
  const EdmCoefficients c = coefficients(sigma);
  return expand_like(c.skip, x) * x + expand_like(c.out, x) * network_out;
}

at::Tensor sample_log_normal_sigma(int64_t n, double p_mean, double p_std, c10::optional<at::Generator> generator) {
  return torch::exp(core::shard_randn({n}, generator, torch::kFloat) * p_std + p_mean);
}

at::Tensor sample_log_logistic_sigma(int64_t n, double loc, double scale, double sigma_min, double sigma_max,
                                     c10::optional<at::Generator> generator) {
  if (!(sigma_min > 0 && sigma_max > sigma_min))
    throw Error("sample_log_logistic_sigma: need 0 < sigma_min < sigma_max");
  // Logistic CDF F(y) = sigmoid((y − loc)/scale) at the bounds; u ~ U(F(ln σ_min), F(ln σ_max)); y = F⁻¹(u).
  auto cdf = [&](double s) { return 1.0 / (1.0 + std::exp(-(std::log(s) - loc) / scale)); };
  const double lo = cdf(sigma_min), hi = cdf(sigma_max);
  const at::Tensor u = core::shard_rand({n}, generator, torch::kDouble) * (hi - lo) + lo;
  const at::Tensor y = torch::logit(u) * scale + loc;
  return torch::exp(y).clamp(sigma_min, sigma_max).to(torch::kFloat);
}

void EdmOptions::validate() const {
  if (!(sigma_data > 0)) throw Error("edm.sigma_data must be positive");
  if (!(p_std > 0)) throw Error("edm.p_std must be positive");
  if (!(sigma_min > 0 && sigma_max > sigma_min)) throw Error("edm: need 0 < sigma_min < sigma_max");
  if (!(rho > 0)) throw Error("edm.rho must be positive");
  if (num_steps < 1) throw Error("edm.num_steps must be at least 1");
  if (sampler != "heun" && sampler != "euler" && sampler != "ddim")
    throw Error("edm.sampler must be \"heun\", \"euler\" or \"ddim\", got \"" + sampler + "\"");
}

}  // namespace mvam::diffusion
