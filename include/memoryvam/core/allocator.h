#pragma once
// How this process's heap keeps freed tensor memory. libtorch's CPU allocator is plain malloc/free, and glibc's
// defaults hand every freed block above its (adaptive) thresholds back to the kernel: a buffer of 128 KiB or more
// is mmap'd and unmapped per allocation, and free space at the top of the heap is trimmed. Each step of a model
// then faults its activations in page by page again. Measured here (bench/README.md, "Inference speed"): a Recap Compressor
// full recompute at the paper's sizes took 5 260 page faults (≈ 21 MB of fresh pages) per call by default and none
// once configured, which made the C++ path slower than eager PyTorch on the same arithmetic.
//
//   mvam::core::configure_allocator();   // once, at the start of main(), before any tensor is made
#include <cstdint>
#include <string>

namespace mvam::core {

/// What configure_allocator() set (or found), for `memoryvam doctor`.
struct AllocatorSettings {
  bool configured = false;      ///< false: glibc's adaptive defaults are in force
  int64_t mmap_threshold = 0;   ///< bytes: larger blocks are mmap'd, smaller ones come from the heap
  int64_t trim_threshold = 0;   ///< bytes of free space at the heap's top kept before returning it
  std::string describe() const;
};

/// Keep freed memory in the process: blocks up to 32 MiB (glibc's maximum for this setting) come from the heap,
/// and up to 256 MiB of free heap top is kept rather than trimmed. The resident set then stays at the process's
/// peak working set, as with PyTorch's caching allocators. Set MVAM_DEFAULT_MALLOC=1 to leave glibc's defaults
/// (or to tune malloc through GLIBC_TUNABLES yourself). Idempotent; returns what is in force.
AllocatorSettings configure_allocator();

/// The settings configure_allocator() put in force in this process (configured = false before it ran).
AllocatorSettings allocator_settings();

/// Minor page faults of this process so far (getrusage): the cost configure_allocator() removes.
int64_t minor_page_faults();

}  // namespace mvam::core
