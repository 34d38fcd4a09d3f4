// Compact checkpoints: weights and metadata only, 16-bit floats, loadable into the float32 model; a weight of
// another dtype is refused rather than cast.
#include "memoryvam/core/compact_checkpoint.h"

#include <torch/torch.h>

#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/safetensors.h"
#include "support/fixture.h"
#include "support/temp_dir.h"

namespace mvam::core {
namespace {

struct TinyImpl : torch::nn::Module {
  TinyImpl() {
    fc = register_module("fc", torch::nn::Linear(16, 32));
    norm = register_module("norm", torch::nn::BatchNorm1d(32));  // an int64 buffer (num_batches_tracked)
  }
  torch::nn::Linear fc{nullptr};
  torch::nn::BatchNorm1d norm{nullptr};
};
TORCH_MODULE(Tiny);

TEST(CompactCheckpoint, KeepsWeightsAndConfigAtHalfTheSize) {
  mvam::test::TempDir dir;
  torch::manual_seed(0);
  Tiny net;
  torch::optim::Adam opt(net->parameters());
  CheckpointInfo info;
  info.step = 7;
  info.config_toml = "[run]\nseed = 1\n";
  save_checkpoint(dir.file("full.safetensors"), *net, &opt, info);
  const auto s = write_compact_checkpoint(dir.file("full.safetensors"), dir.file("small.safetensors"), at::kHalf);
  EXPECT_EQ(s.tensors, 7);  // fc weight, bias; norm weight, bias, running mean, var, count
  EXPECT_LT(s.bytes_out, s.bytes_in / 2);
  const TensorFile f = read_safetensors(dir.file("small.safetensors"));
  EXPECT_EQ(f.tensors.count("optimizer"), 0u);
  EXPECT_EQ(f.tensors.at("model/fc.weight").scalar_type(), at::kHalf);
  EXPECT_EQ(f.tensors.at("model/norm.num_batches_tracked").scalar_type(), at::kLong);
  EXPECT_EQ(f.metadata.at("compact_dtype"), "Half");
  // It loads into the float32 model, with the weights rounded to float16.
  Tiny back;
  const CheckpointInfo got = load_checkpoint(dir.file("small.safetensors"), *back, nullptr, false);
  EXPECT_EQ(got.step, 7);
  EXPECT_EQ(got.config_toml, info.config_toml);
  EXPECT_EQ(back->fc->weight.scalar_type(), at::kFloat);
  EXPECT_TRUE(torch::equal(back->fc->weight, net->fc->weight.to(at::kHalf).to(at::kFloat)));
  EXPECT_TRUE(mvam::test::all_close(back->fc->weight, net->fc->weight, 1e-3));
  // Resuming training from it is refused: it has no optimizer state.
  torch::optim::Adam opt2(back->parameters());
  EXPECT_THROW(load_checkpoint(dir.file("small.safetensors"), *back, &opt2), Error);
  EXPECT_THROW(write_compact_checkpoint(dir.file("full.safetensors"), dir.file("x.safetensors"), at::kInt), Error);
}

TEST(CompactCheckpoint, AWeightOfAnotherDtypeIsRefusedNotCast) {
  mvam::test::TempDir dir;
  Tiny net;
  save_checkpoint(dir.file("a.safetensors"), *net, nullptr, CheckpointInfo{});
  TensorFile f = read_safetensors(dir.file("a.safetensors"));
  f.tensors["model/fc.weight"] = f.tensors.at("model/fc.weight").to(at::kInt);
  write_safetensors(dir.file("b.safetensors"), f);
  Tiny back;
  try {
    load_checkpoint(dir.file("b.safetensors"), *back, nullptr, false);
    FAIL() << "an int32 weight was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'fc.weight' is stored as Int"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mvam::core
