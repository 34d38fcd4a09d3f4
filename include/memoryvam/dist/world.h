#pragma once
// Where this process stands in a data-parallel run: its rank among the world's processes and how they meet.
// Read from torchrun's environment (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT) or set by
// dist/launcher.h for `--nproc N` on one machine.
//
//   mvam::dist::World w = mvam::dist::World::from_env();   // world size 1 when RANK / WORLD_SIZE are absent
//   if (w.distributed()) group = mvam::dist::ProcessGroup::connect(w);
#include <cstdint>
#include <string>

namespace mvam::dist {

struct World {
  int rank = 0;
  int size = 1;
  /// Rank on this machine (selects cuda:LOCAL_RANK on a multi-GPU machine).
  int local_rank = 0;
  /// Host and port of rank 0's rendezvous store (c10d::TCPStore).
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;

  bool distributed() const { return size > 1; }
  bool is_writer() const { return rank == 0; }

  /// Reads torchrun's variables. None set: a world of one. WORLD_SIZE without RANK (or the reverse), a value that
  /// is not an integer in range, or a world > 1 without MASTER_PORT is an mvam::Error naming the variable.
  static World from_env();
  /// Throws mvam::Error unless 0 <= rank < size, 0 <= local_rank < size and 0 < master_port < 65536.
  void validate() const;
};

}  // namespace mvam::dist
