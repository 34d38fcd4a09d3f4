// Training harness: optimizer groups, frozen parameters, warm-up, checkpoint resume, warm start.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>
#include <csignal>

#include <torch/torch.h>

#include "memoryvam/core/batch_shard.h"
#include "memoryvam/core/checkpoint.h"
#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/core/interrupt.h"
#include "memoryvam/core/safetensors.h"
#include "memoryvam/core/seed.h"
#include "memoryvam/train/optimizer.h"
#include "memoryvam/train/trainer.h"
#include "support/fixture.h"
#include "support/ranks.h"

namespace mvam::train {
namespace {

// A toy "backbone + memory" model: body is the base group, memory the 10x group, head optional.
struct ToyImpl : torch::nn::Module {
  explicit ToyImpl(bool with_memory = true) {
    body = register_module("body", torch::nn::Linear(4, 8));
    head = register_module("head", torch::nn::Linear(8, 1));
    if (with_memory) memory = register_module("memory", torch::nn::Linear(8, 8));
  }
  at::Tensor forward(const at::Tensor& x) {
    auto h = torch::relu(body(x));
    if (memory) h = h + memory(h);
    h = torch::dropout(h, 0.2, is_training());
    return head(h);
  }
  torch::nn::Linear body{nullptr}, head{nullptr}, memory{nullptr};
};
TORCH_MODULE(Toy);

// Regression onto a fixed random teacher; the batch for a step comes from a generator seeded by the step,
// dropout and input noise from the global RNG (restored from the checkpoint on resume).
struct ToyTask : TrainTask {
  explicit ToyTask(bool with_memory = true) : model(with_memory) {}
  torch::nn::Module& module() override { return *model; }
  std::vector<ParamGroup> param_groups() override {
    GroupRules r;
    r.memory_prefixes = {"memory."};
    return group_parameters(*model, r);
  }
  StepOutput compute_loss(int64_t step) override {
    auto gen = at::detail::createCPUGenerator(1000 + static_cast<uint64_t>(step));
    auto x = at::randn({16, 4}, gen);
    auto y = x.sum(1, true).sin();
    auto noisy = x + 0.01 * torch::randn_like(x);
    StepOutput out;
    out.loss = torch::mse_loss(model(noisy), y);
    out.samples = 16;
    ++calls;
    return out;
  }
  std::string state_json() const override { return nlohmann::json{{"calls", calls}}.dump(); }
  void load_state_json(const std::string& j) override { calls = nlohmann::json::parse(j)["calls"].get<int64_t>(); }
  Toy model;
  int64_t calls = 0;
};

core::Config toy_config() { return core::Config::from_string("[run]\nseed = 0\n", "toy"); }

TEST(TrainOptimizer, MemoryGroupGetsTenTimesTheLearningRate) {
  torch::manual_seed(0);
  Toy m;
  GroupRules r;
  r.memory_prefixes = {"memory."};
  auto groups = group_parameters(*m, r);
  ASSERT_EQ(groups.size(), 2u);
  EXPECT_EQ(groups[0].name, "base");
  EXPECT_EQ(groups[1].name, "memory");
  EXPECT_EQ(groups[1].param_names, (std::vector<std::string>{"memory.weight", "memory.bias"}));
  OptimizerOptions o;
  o.lr(1e-3).weight_decay(0.0).grad_clip(0.0);
  GroupedOptimizer opt(groups, o);

  // Adam's first step moves each coordinate by lr * g / (|g| + eps) ~ lr: measure it per group.
  auto before_body = m->body->weight.detach().clone();
  auto before_mem = m->memory->weight.detach().clone();
  m->eval();
  auto loss = m(torch::randn({8, 4})).pow(2).mean();
  opt.zero_grad();
  loss.backward();
  opt.step(0);
  EXPECT_DOUBLE_EQ(opt.lr("base"), 1e-3);
  EXPECT_DOUBLE_EQ(opt.lr("memory"), 1e-2);
  auto d_body = (m->body->weight.detach() - before_body).abs();
  auto d_mem = (m->memory->weight.detach() - before_mem).abs();
  // Coordinates with a non-negligible gradient move by exactly lr (up to eps / |g|).
  auto g_body = m->body->weight.grad().abs() > 1e-4;
  auto g_mem = m->memory->weight.grad().abs() > 1e-4;
  ASSERT_GT(g_body.sum().item<int64_t>(), 0);
  ASSERT_GT(g_mem.sum().item<int64_t>(), 0);
  EXPECT_TRUE(mvam::test::all_close(d_body.masked_select(g_body), torch::full({g_body.sum().item<int64_t>()}, 1e-3), 1e-6));
  EXPECT_TRUE(mvam::test::all_close(d_mem.masked_select(g_mem), torch::full({g_mem.sum().item<int64_t>()}, 1e-2), 1e-5));
}

TEST(TrainOptimizer, FrozenParametersGetNoGradientAndNoUpdate) {
  torch::manual_seed(1);
  Toy m;
  GroupRules r;
  r.frozen_prefixes = {"body."};
  r.memory_prefixes = {"memory."};
  auto groups = group_parameters(*m, r);
  for (const auto& g : groups)
    for (const auto& n : g.param_names) EXPECT_NE(n.rfind("body.", 0), 0u) << n << " should be frozen";
  EXPECT_FALSE(m->body->weight.requires_grad());
  OptimizerOptions o;
  o.lr(1e-2);
  GroupedOptimizer opt(groups, o);
  EXPECT_EQ(opt.num_trainable(), 8 * 8 + 8 + 8 + 1);
  auto before = m->body->weight.detach().clone();
  auto head_before = m->head->weight.detach().clone();
  for (int i = 0; i < 3; ++i) {
    opt.zero_grad();
    m(torch::randn({8, 4})).pow(2).mean().backward();
    opt.step(i);
  }
  EXPECT_FALSE(m->body->weight.grad().defined());
  EXPECT_TRUE(torch::equal(m->body->weight, before));
  EXPECT_FALSE(torch::equal(m->head->weight, head_before));
}

TEST(TrainOptimizer, WarmupIsLinearAndOptionsAreValidated) {
  Toy m;
  OptimizerOptions o;
  o.lr(1e-3).warmup_steps(4);
  GroupedOptimizer opt(group_parameters(*m, {}), o);
  EXPECT_DOUBLE_EQ(opt.base_lr(0), 0.25e-3);
  EXPECT_DOUBLE_EQ(opt.base_lr(3), 1e-3);
  EXPECT_DOUBLE_EQ(opt.base_lr(100), 1e-3);
  EXPECT_THROW(OptimizerOptions().lr(0.0).validate(), mvam::Error);
  EXPECT_THROW(OptimizerOptions().grad_clip(-1).validate(), mvam::Error);
  EXPECT_THROW(opt.lr("nope"), mvam::Error);
}

TEST(TrainTrainer, OverfitsAFixedBatch) {
  torch::manual_seed(2);
  struct Fixed : ToyTask {
    StepOutput compute_loss(int64_t) override {
      StepOutput out;
      model->eval();
      auto gen = at::detail::createCPUGenerator(7);
      auto x = at::randn({16, 4}, gen);
      out.loss = torch::mse_loss(model(x), x.sum(1, true).sin());
      out.samples = 16;
      return out;
    }
  } task;
  mvam::test::TempDir dir;
  TrainerOptions o;
  o.run_dir = dir.path();
  o.max_steps = 200;
  o.checkpoint_every = 0;
  o.optimizer.lr(1e-2);
  auto s = run_training(task, o, toy_config());
  ASSERT_EQ(s.losses.size(), 200u);
  EXPECT_LT(s.losses.back(), 0.1 * s.losses.front()) << "first " << s.losses.front() << " last " << s.losses.back();
}

// Kill after step 5 (checkpoint at 4), resume, finish at 8: the losses must equal an uninterrupted run's.
TEST(TrainTrainer, ResumeAfterKillReachesTheSameLossBitExactly) {
  TrainerOptions o;
  o.max_steps = 8;
  o.checkpoint_every = 2;
  o.log_every = 1;
  o.optimizer.lr(1e-2).warmup_steps(3);

  mvam::test::TempDir ref_dir;
  torch::manual_seed(3);
  ToyTask ref;
  o.run_dir = ref_dir.path();
  auto full = run_training(ref, o, toy_config());
  ASSERT_EQ(full.losses.size(), 8u);

  mvam::test::TempDir dir;
  o.run_dir = dir.path();
  {
    torch::manual_seed(3);
    ToyTask killed;
    TrainerOptions ko = o;
    ko.on_step = [](int64_t step) {
      if (step == 5) throw std::runtime_error("simulated kill");
    };
    EXPECT_THROW(run_training(killed, ko, toy_config()), std::runtime_error);
  }
  ASSERT_TRUE(latest_checkpoint(dir.path()).has_value());
  EXPECT_EQ(core::read_checkpoint_info(*latest_checkpoint(dir.path())).step, 4);

  torch::manual_seed(999);  // a different seed: everything must come from the checkpoint
  ToyTask resumed;
  auto rest = run_training(resumed, o, toy_config());
  EXPECT_EQ(rest.start_step, 4);
  EXPECT_EQ(resumed.calls, 8);  // task state came back from extra_json
  ASSERT_EQ(rest.losses.size(), 4u);
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(rest.losses[i], full.losses[4 + i]) << "step " << 5 + i;
  for (const auto& [a, b] : {std::make_pair(&ref.model->head->weight, &resumed.model->head->weight)})
    EXPECT_TRUE(torch::equal(*a, *b));

  // metrics.jsonl: steps 1..8 once each (the killed run's step 5 line was dropped on resume).
  std::ifstream in(dir.file("metrics.jsonl"));
  std::vector<int64_t> steps;
  for (std::string line; std::getline(in, line);) steps.push_back(nlohmann::json::parse(line)["step"].get<int64_t>());
  EXPECT_EQ(steps, (std::vector<int64_t>{1, 2, 3, 4, 5, 6, 7, 8}));
  EXPECT_TRUE(std::filesystem::exists(dir.file("config.toml")));
  // keep_checkpoints = 2: only steps 6 and 8 remain.
  int n = 0;
  for (auto& e : std::filesystem::directory_iterator(dir.file("checkpoints"))) n += e.path().extension() == ".safetensors";
  EXPECT_EQ(n, 2);
}

// keep_every keeps the checkpoints at its multiples beside the newest two, across a resume too.
TEST(TrainTrainer, KeepEveryKeepsTheCheckpointsOfALearningCurve) {
  mvam::test::TempDir dir;
  torch::manual_seed(3);
  TrainerOptions o;
  o.run_dir = dir.path();
  o.max_steps = 6;
  o.checkpoint_every = 1;
  o.keep_every = 3;
  ToyTask first;
  run_training(first, o, toy_config());
  o.max_steps = 11;
  ToyTask resumed;
  run_training(resumed, o, toy_config());
  std::vector<int64_t> steps;
  for (const auto& e : std::filesystem::directory_iterator(dir.file("checkpoints")))
    steps.push_back(core::read_checkpoint_info(e.path().string()).step);
  std::sort(steps.begin(), steps.end());
  EXPECT_EQ(steps, (std::vector<int64_t>{3, 6, 9, 10, 11}));
}

TEST(TrainTrainer, WarmStartLoadsMatchingWeightsAndKeepsNewOnesFresh) {
  mvam::test::TempDir dir;
  torch::manual_seed(4);
  ToyTask memoryless(/*with_memory=*/false);
  TrainerOptions o;
  o.run_dir = dir.path();
  o.max_steps = 3;
  auto s = run_training(memoryless, o, toy_config());

  torch::manual_seed(5);
  Toy with_memory(true);
  auto fresh_memory = with_memory->memory->weight.detach().clone();
  auto report = warm_start(*with_memory, s.last_checkpoint);
  EXPECT_EQ(report.initialised, (std::vector<std::string>{"memory.bias", "memory.weight"}));
  EXPECT_EQ(report.loaded.size(), 4u);
  EXPECT_TRUE(report.ignored.empty());
  EXPECT_TRUE(torch::equal(with_memory->body->weight, memoryless.model->body->weight));
  EXPECT_TRUE(torch::equal(with_memory->memory->weight, fresh_memory));

  // A width mismatch is refused with the tensor's name.
  struct Wide : torch::nn::Module {
    Wide() { body = register_module("body", torch::nn::Linear(4, 9)); }
    torch::nn::Linear body{nullptr};
  } wide;
  try {
    warm_start(wide, s.last_checkpoint);
    FAIL() << "expected an error";
  } catch (const mvam::Error& e) {
    EXPECT_NE(std::string(e.what()).find("body."), std::string::npos) << e.what();
  }
}

TEST(TrainTrainer, WarmStartRefusesAnotherDtypeInsteadOfCasting) {
  mvam::test::TempDir dir;
  torch::manual_seed(4);
  ToyTask memoryless(/*with_memory=*/false);
  TrainerOptions o;
  o.run_dir = dir.path();
  o.max_steps = 1;
  auto s = run_training(memoryless, o, toy_config());
  // The same checkpoint with one weight rewritten as int32 of the right shape.
  auto f = mvam::core::read_safetensors(s.last_checkpoint);
  f.tensors["model/body.weight"] = f.tensors["model/body.weight"].to(torch::kInt);
  const std::string path = dir.file("int.safetensors");
  mvam::core::write_safetensors(path, f);
  Toy toy(false);
  try {
    warm_start(*toy, path);
    FAIL() << "an int32 weight was cast and loaded";
  } catch (const mvam::Error& e) {
    EXPECT_NE(std::string(e.what()).find("'body.weight' is stored as Int but the model expects Float"), std::string::npos)
        << e.what();
  }
}

TEST(TrainTrainer, AStopSignalKeepsTheFinishedStepAndResumes) {
  mvam::test::TempDir dir;
  torch::manual_seed(4);
  ToyTask task;
  TrainerOptions o;
  o.run_dir = dir.path();
  o.max_steps = 6;
  o.checkpoint_every = 0;
  o.on_step = [](int64_t step) {
    if (step == 2) mvam::core::request_stop_for_test(SIGINT);
  };
  EXPECT_THROW(run_training(task, o, toy_config()), mvam::core::Interrupted);
  mvam::core::request_stop_for_test(0);
  const auto kept = latest_checkpoint(dir.path());
  ASSERT_TRUE(kept.has_value());
  EXPECT_EQ(mvam::core::read_checkpoint_info(*kept).step, 2);
  o.on_step = nullptr;
  o.resume = true;
  const auto s = run_training(task, o, toy_config());
  EXPECT_EQ(s.start_step, 2);
  EXPECT_EQ(s.end_step, 6);
}

TEST(TrainTrainer, ResumingWithABudgetBelowTheSavedStepIsRefused) {
  mvam::test::TempDir dir;
  torch::manual_seed(8);
  ToyTask task;
  TrainerOptions o;
  o.run_dir = dir.path();
  o.max_steps = 6;
  o.checkpoint_every = 0;
  ASSERT_EQ(run_training(task, o, toy_config()).end_step, 6);
  const auto last = latest_checkpoint(dir.path());
  ASSERT_TRUE(last);
  const auto written = std::filesystem::last_write_time(*last);
  o.max_steps = 6;  // the same budget again: nothing to do, not an error
  EXPECT_EQ(run_training(task, o, toy_config()).end_step, 6);
  o.max_steps = 3;
  try {
    run_training(task, o, toy_config());
    FAIL() << "expected the smaller budget to be refused";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("already holds step 6"), std::string::npos) << e.what();
  }
  EXPECT_EQ(latest_checkpoint(dir.path()), last);  // nothing re-saved
  EXPECT_EQ(std::filesystem::last_write_time(*last), written);
}

TEST(TrainTrainer, TimeBudgetStopsAndCheckpoints) {
  mvam::test::TempDir dir;
  torch::manual_seed(6);
  ToyTask task;
  TrainerOptions o;
  o.run_dir = dir.path();
  o.max_steps = 1000000;
  o.minutes = 0.5 / 60.0;  // half a second
  auto s = run_training(task, o, toy_config());
  EXPECT_FALSE(s.reached_max_steps);
  EXPECT_GT(s.end_step, 0);
  EXPECT_EQ(core::read_checkpoint_info(s.last_checkpoint).step, s.end_step);
}

// Data-parallel: a regression whose batch is drawn as batch rows (core/batch_shard.h), so that two ranks of 8 see
// exactly the 16 rows one process sees.
struct ShardedToyTask : TrainTask {
  ShardedToyTask() : model(/*with_memory=*/false) {}
  torch::nn::Module& module() override { return *model; }
  std::vector<ParamGroup> param_groups() override { return group_parameters(*model, {}); }
  StepOutput compute_loss(int64_t step) override {
    model->eval();  // no dropout (its masks are not batch-row draws)
    auto gen = at::detail::createCPUGenerator(1000 + static_cast<uint64_t>(step));
    const at::Tensor x = core::shard_randn({batch, 4}, gen, at::kFloat);
    const at::Tensor noisy = x + 0.01 * core::shard_randn({batch, 4}, c10::nullopt, at::kFloat);  // global RNG
    StepOutput out;
    out.loss = torch::mse_loss(model(noisy), x.sum(1, true).sin());
    out.samples = batch;
    return out;
  }
  Toy model;
  int64_t batch = 16;
};

/// The toy's run options for a data-parallel test: 5 steps, a checkpoint every 2.
TrainerOptions sharded_options(const std::string& dir, std::shared_ptr<dist::ProcessGroup> group = nullptr) {
  TrainerOptions o;
  o.run_dir = dir;
  o.max_steps = 5;
  o.checkpoint_every = 2;
  o.log_every = 1;
  o.optimizer.lr(1e-2).warmup_steps(2);
  o.group = std::move(group);
  return o;
}

at::Tensor flat_weights(torch::nn::Module& m) {
  std::vector<at::Tensor> v;
  for (const auto& p : m.parameters()) v.push_back(p.detach().reshape({-1}));
  return torch::cat(v);
}

TEST(TrainDataParallel, TwoRanksOfEightEndWhereOneProcessOfSixteenEnds) {
  mvam::test::TempDir single_dir, ranks_dir;
  torch::manual_seed(5);
  ShardedToyTask single;
  const auto s = run_training(single, sharded_options(single_dir.path()), toy_config());
  const at::Tensor expected = flat_weights(*single.model);

  const auto codes = mvam::test::run_ranks(2, [&](int rank, const dist::World& w) {
    auto group = dist::ProcessGroup::connect(w);
    torch::manual_seed(5);
    ShardedToyTask task;
    task.batch = 8;
    const auto r = run_training(task, sharded_options(ranks_dir.path(), group), toy_config());
    // Same weights (to float rounding), the same logged losses, and the global batch's throughput.
    const double diff = (flat_weights(*task.model) - expected).abs().max().item<double>();
    double loss_diff = 0;
    for (size_t i = 0; i < r.losses.size(); ++i) loss_diff = std::max(loss_diff, std::abs(r.losses[i] - s.losses[i]));
    std::fprintf(stderr, "rank %d: max weight diff %.3g, max loss diff %.3g\n", rank, diff, loss_diff);
    return diff <= 1e-6 && loss_diff <= 1e-6 && r.losses.size() == 5 && r.comm_share > 0 ? 0 : 10;
  });
  ASSERT_EQ(codes, (std::vector<int>{0, 0}));
  // Rank 0 alone wrote: one metrics line per step, checkpoints that record the world size.
  std::ifstream in(ranks_dir.file("metrics.jsonl"));
  int lines = 0;
  for (std::string line; std::getline(in, line);) {
    ++lines;
    EXPECT_TRUE(nlohmann::json::parse(line).contains("comm_share"));
  }
  EXPECT_EQ(lines, 5);
  const auto info = core::read_checkpoint_info(*latest_checkpoint(ranks_dir.path()));
  EXPECT_EQ(info.step, 5);
  EXPECT_EQ(nlohmann::json::parse(info.extra_json)["world_size"].get<int64_t>(), 2);
}

TEST(TrainDataParallel, ARankThatDiesStopsTheOtherWithAnErrorWithinTheTimeout) {
  mvam::test::TempDir dir;
  const auto t0 = std::chrono::steady_clock::now();
  const auto codes = mvam::test::run_ranks(2, [&](int rank, const dist::World& w) {
    dist::GroupOptions go;
    go.timeout = std::chrono::seconds(20);
    auto group = dist::ProcessGroup::connect(w, go);
    ShardedToyTask task;
    task.batch = 8;
    TrainerOptions o = sharded_options(dir.path(), group);
    o.max_steps = 50;
    if (rank == 1) o.on_step = [](int64_t step) { if (step == 2) ::_exit(9); };
    try {
      run_training(task, o, toy_config());
    } catch (const Error& e) {
      return std::string(e.what()).find("another rank died") != std::string::npos ? 0 : 11;
    }
    return 12;
  });
  EXPECT_EQ(codes, (std::vector<int>{0, 9}));
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 60.0);
}

TEST(TrainDataParallel, ResumingWithAnotherWorldSizeIsRefusedWithTheReason) {
  mvam::test::TempDir dir;
  {
    ShardedToyTask alone;
    TrainerOptions o = sharded_options(dir.path());
    o.max_steps = 2;
    run_training(alone, o, toy_config());
  }
  const auto codes = mvam::test::run_ranks(2, [&](int, const dist::World& w) {
    auto group = dist::ProcessGroup::connect(w);
    ShardedToyTask task;
    task.batch = 8;
    try {
      run_training(task, sharded_options(dir.path(), group), toy_config());
    } catch (const Error& e) {
      const std::string m = e.what();
      return m.find("run of 1 process(es) and this run has 2") != std::string::npos &&
                     m.find("--nproc 1") != std::string::npos
                 ? 0
                 : 11;
    }
    return 12;
  });
  EXPECT_EQ(codes, (std::vector<int>{0, 0}));
  EXPECT_EQ(core::read_checkpoint_info(*latest_checkpoint(dir.path())).step, 2);  // nothing was overwritten
}

TEST(TrainDataParallel, AStopSignalOnOneRankStopsEveryRankAtTheSameCheckpoint) {
  mvam::test::TempDir dir;
  const auto codes = mvam::test::run_ranks(2, [&](int rank, const dist::World& w) {
    auto group = dist::ProcessGroup::connect(w);
    ShardedToyTask task;
    task.batch = 8;
    TrainerOptions o = sharded_options(dir.path(), group);
    o.max_steps = 50;
    if (rank == 1) o.on_step = [](int64_t step) { if (step == 3) core::request_stop_for_test(SIGINT); };
    try {
      run_training(task, o, toy_config());
    } catch (const core::Interrupted& e) {
      return 40 + rank;
    }
    return 12;
  });
  EXPECT_EQ(codes, (std::vector<int>{40, 41}));
  EXPECT_EQ(core::read_checkpoint_info(*latest_checkpoint(dir.path())).step, 3);
}

}  // namespace
}  // namespace mvam::train
