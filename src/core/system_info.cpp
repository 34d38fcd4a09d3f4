#include "memoryvam/core/system_info.h"

#include <dlfcn.h>

#include <cstdlib>
#include <link.h>

#include <filesystem>

#include <torch/torch.h>
#include <torch/version.h>

namespace mvam::core {

std::vector<std::string> loaded_libraries() {
  std::vector<std::string> out;
  dl_iterate_phdr(
      [](dl_phdr_info* info, size_t, void* data) {
        auto* v = static_cast<std::vector<std::string>*>(data);
        if (info->dlpi_name && info->dlpi_name[0]) {
          std::error_code ec;
          auto p = std::filesystem::canonical(info->dlpi_name, ec);
          v->push_back(ec ? std::string(info->dlpi_name) : p.string());
        }
        return 0;
      },
      &out);
  return out;
}

static BlasInfo detect_blas(std::vector<std::string>* candidates) {
  BlasInfo b;
  b.vendor = "unknown";
  for (const auto& lib : loaded_libraries()) {
    const std::string name = std::filesystem::path(lib).filename().string();
    if (lib.find("blas") == std::string::npos && lib.find("lapack") == std::string::npos &&
        lib.find("mkl") == std::string::npos && lib.find("blis") == std::string::npos)
      continue;
    candidates->push_back(lib);
    if (name.rfind("libblas", 0) == 0 || name.rfind("libopenblas", 0) == 0 || name.rfind("libmkl", 0) == 0 ||
        name.rfind("libblis", 0) == 0)
      if (b.library.empty()) b.library = lib;
  }
  // Symbols tell the implementation apart even when the file is the generic libblas.so.3 alternative.
  using ConfigFn = char* (*)();
  if (auto cfg = reinterpret_cast<ConfigFn>(dlsym(RTLD_DEFAULT, "openblas_get_config"))) {
    b.vendor = "OpenBLAS";
    b.details = cfg();
    b.threads = blas_threads();
    // The kernels decide its speed: a DYNAMIC_ARCH build picks them for the CPU unless OPENBLAS_CORETYPE names them.
    if (auto core = reinterpret_cast<ConfigFn>(dlsym(RTLD_DEFAULT, "openblas_get_corename"))) b.kernels = core();
    if (const char* forced = std::getenv("OPENBLAS_CORETYPE"); forced && *forced) b.kernels_env = forced;
  } else if (dlsym(RTLD_DEFAULT, "mkl_get_max_threads")) {
    b.vendor = "MKL";
  } else if (dlsym(RTLD_DEFAULT, "bli_info_get_version_str")) {
    b.vendor = "BLIS";
  } else if (!b.library.empty() && b.library.find("/blas/") != std::string::npos) {
    // Debian's netlib reference implementation lives in .../blas/libblas.so.3.
    b.vendor = "reference";
  }
  return b;
}

int blas_threads() {
  using ThreadsFn = int (*)();
  static const ThreadsFn get = [] {
    for (const char* name : {"openblas_get_num_threads", "MKL_Get_Max_Threads"})
      if (auto f = reinterpret_cast<ThreadsFn>(dlsym(RTLD_DEFAULT, name))) return f;
    return static_cast<ThreadsFn>(nullptr);
  }();
  return get ? get() : 0;
}

bool set_blas_threads(int threads) {
  using SetFn = void (*)(int);
  // MKL's C entry point by its real name (its lower-case symbol is the Fortran one, which takes a pointer).
  for (const char* name : {"openblas_set_num_threads", "MKL_Set_Num_Threads"})
    if (auto set = reinterpret_cast<SetFn>(dlsym(RTLD_DEFAULT, name))) {
      set(threads);
      return true;
    }
  return false;
}

SystemInfo system_info() {
  SystemInfo s;
  s.torch_version = TORCH_VERSION;
  s.blas = detect_blas(&s.blas_candidates);
  s.intra_op_threads = at::get_num_threads();
  s.inter_op_threads = at::get_num_interop_threads();
  s.cuda_available = torch::cuda::is_available();
  s.cuda_devices = s.cuda_available ? static_cast<int>(torch::cuda::device_count()) : 0;
  return s;
}

}  // namespace mvam::core
