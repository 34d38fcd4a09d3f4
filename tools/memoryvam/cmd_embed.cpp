// memoryvam embed --data FILE.hdf5: the per-frame embedding cache next to each dataset (mvam::train::embed_dataset).
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "memoryvam/core/error.h"
#include "memoryvam/train/embed.h"
#include "memoryvam/train/training_data.h"

namespace mvam::cli {

void add_embed_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("embed", "precompute the frozen frame encoder's per-frame embeddings of datasets");
  auto opts = std::make_shared<PresetOptions>();
  auto data = std::make_shared<std::vector<std::string>>();
  auto out = std::make_shared<std::string>();
  opts->add_to(cmd);
  cmd->add_option("--data", *data, "dataset .hdf5 files or folders of them")->required();
  cmd->add_option("--out", *out, "output file (one dataset only; default: FILE.embeddings.safetensors next to it)");
  cmd->callback([opts, data, out] {
    const auto files = train::expand_dataset_paths(*data);
    if (!out->empty() && files.size() != 1) throw Error("embed: --out needs exactly one dataset; omit it for several");
    const auto cfg = opts->resolve();
    for (const auto& f : files) std::printf("%s\n", train::embed_dataset(cfg, f, *out).c_str());
  });
}

}  // namespace mvam::cli
