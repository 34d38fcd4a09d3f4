#pragma once
// What `memoryvam doctor` reports about this process: libtorch build, the BLAS library actually loaded
// (read from the process's loaded shared objects, so a reference-BLAS fallback is caught), threads, CUDA.
#include <string>
#include <vector>

namespace mvam::core {

struct BlasInfo {
  std::string library;      ///< resolved path of the loaded BLAS shared object ("" if none found)
  std::string vendor;       ///< "OpenBLAS", "reference", "MKL", "BLIS" or "unknown"
  std::string details;      ///< e.g. OpenBLAS's config string
  std::string kernels;      ///< OpenBLAS's kernel family in use, e.g. "Haswell" ("" for other libraries)
  std::string kernels_env;  ///< OPENBLAS_CORETYPE when the environment sets it (it then chose `kernels`)
  int threads = 0;          ///< BLAS threads where the library reports them
  bool is_reference() const { return vendor == "reference"; }
};

struct SystemInfo {
  std::string torch_version;
  BlasInfo blas;
  int intra_op_threads = 0;
  int inter_op_threads = 0;
  bool cuda_available = false;
  int cuda_devices = 0;
  std::vector<std::string> blas_candidates;  ///< every loaded object whose name mentions blas/lapack
};

SystemInfo system_info();

/// The loaded BLAS's own thread count now (OpenBLAS or MKL, found by symbol once), 0 where it does not say.
int blas_threads();

/// Sets the loaded BLAS's own thread count (OpenBLAS or MKL, found by symbol); false where the library has no such
/// call. libtorch's intra-op threads are separate (torch::set_num_threads).
bool set_blas_threads(int threads);

/// Resolved paths of every shared object loaded into this process.
std::vector<std::string> loaded_libraries();

}  // namespace mvam::core
