#include "memoryvam/core/checkpoint.h"

#include <limits>

#include <torch/torch.h>

#include "memoryvam/core/error.h"
#include "memoryvam/core/module_io.h"
#include "memoryvam/core/safetensors.h"
#include "support/fixture.h"

namespace {

struct NetImpl : torch::nn::Module {
  NetImpl() {
    fc1 = register_module("fc1", torch::nn::Linear(4, 8));
    norm = register_module("norm", torch::nn::BatchNorm1d(8));
    fc2 = register_module("fc2", torch::nn::Linear(8, 2));
  }
  at::Tensor forward(const at::Tensor& x) { return fc2(torch::relu(norm(fc1(x)))); }
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
  torch::nn::BatchNorm1d norm{nullptr};
};
TORCH_MODULE(Net);

double train_step(Net& net, torch::optim::Optimizer& opt) {
  const at::Tensor x = torch::randn({16, 4});
  const at::Tensor loss = net->forward(x).pow(2).mean();
  opt.zero_grad();
  loss.backward();
  opt.step();
  return loss.item<double>();
}

bool same_state(const torch::nn::Module& a, const torch::nn::Module& b) {
  const auto sa = mvam::core::module_state(a), sb = mvam::core::module_state(b);
  if (sa.size() != sb.size()) return false;
  for (const auto& [k, v] : sa)
    if (!sb.count(k) || !torch::equal(v, sb.at(k))) return false;
  return true;
}

TEST(Checkpoint, ResumesBitExactly) {
  mvam::test::TempDir dir;
  torch::manual_seed(1);
  Net a;
  torch::optim::AdamW opt_a(a->parameters(), torch::optim::AdamWOptions(1e-2));
  for (int i = 0; i < 3; ++i) train_step(a, opt_a);
  mvam::core::save_checkpoint(dir.file("c.safetensors"), *a, &opt_a, {3, "[run]\nseed = 1\n", R"({"epoch": 2})"});

  // The uninterrupted run continues ...
  std::vector<double> ref;
  for (int i = 0; i < 3; ++i) ref.push_back(train_step(a, opt_a));

  // ... and a fresh process-like state restored from the checkpoint must follow it exactly.
  torch::manual_seed(999);
  Net b;
  torch::optim::AdamW opt_b(b->parameters(), torch::optim::AdamWOptions(1e-2));
  const auto info = mvam::core::load_checkpoint(dir.file("c.safetensors"), *b, &opt_b);
  EXPECT_EQ(info.step, 3);
  EXPECT_EQ(info.config_toml, "[run]\nseed = 1\n");
  EXPECT_EQ(info.extra_json, R"({"epoch": 2})");
  for (int i = 0; i < 3; ++i) EXPECT_EQ(train_step(b, opt_b), ref[i]) << "step " << i;
  EXPECT_TRUE(same_state(*a, *b));
}

TEST(Checkpoint, WeightsAreReadableAsPlainSafetensors) {
  mvam::test::TempDir dir;
  Net a;
  mvam::core::save_checkpoint(dir.file("c.safetensors"), *a, nullptr, {7, "", "{}"});
  const auto f = mvam::core::read_safetensors(dir.file("c.safetensors"));
  EXPECT_TRUE(f.tensors.count("model/fc1.weight"));
  EXPECT_TRUE(f.tensors.count("model/norm.running_mean"));
  EXPECT_EQ(f.metadata.at("format"), "memoryvam-checkpoint-v1");
  EXPECT_EQ(mvam::core::read_checkpoint_info(dir.file("c.safetensors")).step, 7);
}

TEST(Checkpoint, RejectsMismatchedModel) {
  mvam::test::TempDir dir;
  Net a;
  mvam::core::save_checkpoint(dir.file("c.safetensors"), *a, nullptr, {});
  torch::nn::Linear other(4, 8);
  EXPECT_THROW(mvam::core::load_checkpoint(dir.file("c.safetensors"), *other, nullptr), mvam::Error);
  // Same names, different shape.
  struct Wide : torch::nn::Module {
    Wide() { register_module("fc1", torch::nn::Linear(5, 8)); }
  };
  mvam::core::TensorFile f;
  f.tensors["fc1.weight"] = torch::zeros({8, 4});
  f.tensors["fc1.bias"] = torch::zeros({8});
  Wide w;
  try {
    mvam::core::load_module_state(w, f.tensors, "w.safetensors");
    FAIL();
  } catch (const mvam::Error& e) {
    EXPECT_NE(std::string(e.what()).find("fc1.weight"), std::string::npos) << e.what();
  }
}

TEST(Checkpoint, NaNWeightsAreRefusedByNameAndFile) {
  // A diverged run's weights used to load and surface only as NaN actions ("check the input").
  mvam::test::TempDir dir;
  Net a;
  {
    torch::NoGradGuard no_grad;
    a->fc2->weight[1][3] = std::numeric_limits<float>::quiet_NaN();
  }
  mvam::core::save_checkpoint(dir.file("nan.safetensors"), *a, nullptr, {});
  Net b;
  try {
    mvam::core::load_checkpoint(dir.file("nan.safetensors"), *b, nullptr);
    FAIL() << "NaN weights were loaded";
  } catch (const mvam::Error& e) {
    EXPECT_NE(std::string(e.what()).find("nan.safetensors: weight 'fc2.weight' holds NaN or infinite values"),
              std::string::npos) << e.what();
  }
}

TEST(Checkpoint, RejectsPlainWeightFiles) {
  mvam::test::TempDir dir;
  Net a;
  mvam::core::save_module(*a, dir.file("w.safetensors"));
  EXPECT_THROW(mvam::core::load_checkpoint(dir.file("w.safetensors"), *a, nullptr), mvam::Error);
  Net b;
  mvam::core::load_module(*b, dir.file("w.safetensors"));
  EXPECT_TRUE(same_state(*a, *b));
}

TEST(Checkpoint, CountsParameters) {
  Net a;
  EXPECT_EQ(mvam::core::count_parameters(*a), 4 * 8 + 8 + 8 + 8 + 8 * 2 + 2);
  a->fc1->weight.set_requires_grad(false);
  EXPECT_EQ(mvam::core::count_parameters(*a, /*trainable_only=*/true), 8 + 8 + 8 + 8 * 2 + 2);
}

}  // namespace
