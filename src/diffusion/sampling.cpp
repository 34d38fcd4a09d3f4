#include "memoryvam/diffusion/sampling.h"

#include <cmath>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/shape.h"

namespace mvam::diffusion {

namespace {
void check_range(int64_t n, double sigma_min, double sigma_max, const char* what) {
  if (n < 1) throw Error(std::string(what) + ": need at least one step");
  if (!(sigma_min > 0 && sigma_max >= sigma_min)) throw Error(std::string(what) + ": need 0 < sigma_min <= sigma_max");
}
at::Tensor append_zero(const at::Tensor& s) { return torch::cat({s, torch::zeros({1}, s.options())}); }
}  // namespace

at::Tensor exponential_sigmas(int64_t n, double sigma_min, double sigma_max) {
  check_range(n, sigma_min, sigma_max, "exponential_sigmas");
  const at::Tensor logs = torch::linspace(std::log(sigma_max), std::log(sigma_min), n, torch::kDouble);
  return append_zero(torch::exp(logs)).to(torch::kFloat);
}

at::Tensor karras_sigmas(int64_t n, double sigma_min, double sigma_max, double rho) {
  check_range(n, sigma_min, sigma_max, "karras_sigmas");
  const at::Tensor ramp = torch::linspace(0.0, 1.0, n, torch::kDouble);
  const double lo = std::pow(sigma_min, 1.0 / rho), hi = std::pow(sigma_max, 1.0 / rho);
  return append_zero(torch::pow(hi + ramp * (lo - hi), rho)).to(torch::kFloat);
}

at::Tensor ddim_step(const at::Tensor& x, const at::Tensor& denoised, double sigma, double sigma_next) {
  const double ratio = sigma_next / sigma;
  return ratio * x + (1.0 - ratio) * denoised;
}

at::Tensor euler_step(const at::Tensor& x, const at::Tensor& denoised, double sigma, double sigma_next) {
  return x + (sigma_next - sigma) * (x - denoised) / sigma;
}

EdmSampler parse_edm_sampler(const std::string& name, const std::string& what) {
  if (name == "euler") return EdmSampler::kEuler;
  if (name == "heun") return EdmSampler::kHeun;
  if (name == "ddim") return EdmSampler::kDdim;
  throw Error(what + " must be \"euler\", \"heun\" or \"ddim\", got \"" + name + "\"");
}

at::Tensor sample_edm(const Denoiser& denoiser, const at::Tensor& x_init, const at::Tensor& sigmas, EdmSampler sampler) {
  check_dim(sigmas, 1, "sampler sigmas");
  const auto s = sigmas.to(torch::kCPU, torch::kDouble).contiguous();
  const double* sv = s.data_ptr<double>();
  const int64_t n = s.numel() - 1;
  const int64_t b = x_init.size(0);
  auto level = [&](double v) { return torch::full({b}, v, x_init.options()); };
  at::Tensor x = x_init;
  for (int64_t i = 0; i < n; ++i) {
    const double sig = sv[i], next = sv[i + 1];
    const at::Tensor d = denoiser(x, level(sig));
    if (sampler == EdmSampler::kDdim) {
      x = ddim_step(x, d, sig, next);
    } else if (sampler == EdmSampler::kEuler || next == 0.0) {
      x = euler_step(x, d, sig, next);
    } else {
      // Heun: average the slopes at σ and at the Euler prediction for σ_next (EDM Algorithm 1, S_churn = 0).
      const at::Tensor slope = (x - d) / sig;
      const at::Tensor x_euler = x + (next - sig) * slope;
      const at::Tensor slope_next = (x_euler - denoiser(x_euler, level(next))) / next;
      x = x + (next - sig) * 0.5 * (slope + slope_next);
    }
  }
  return x;
}

}  // namespace mvam::diffusion
