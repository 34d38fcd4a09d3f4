cmake_minimum_required(VERSION 3.22)
project(memoryvam VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

option(MVAM_BUILD_TESTS "Build the GoogleTest suite" ON)
option(MVAM_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(MVAM_USE_CCACHE "Compile through ccache when it is installed" ON)
# OFF: the model, training, policy and server areas only (libtorch, HDF5 and the header libraries), for a GPU machine
# that has PyTorch but not MuJoCo, EGL/OSMesa, FFmpeg, PLplot or libpng: no sim, collect or eval area, and the CLI
# without the commands that run the simulator (collect, eval, demo, ...).
option(MVAM_WITH_SIM "Build the simulator, collection and evaluation areas and their commands" ON)
# OFF: no policy server, wire codec or client library (no Boost or msgpack-cxx needed); needs MVAM_WITH_SIM=OFF, as
# evaluation's served rollouts use the client.
option(MVAM_WITH_SERVER "Build the policy server, its wire codec and client library and the serve command" ON)
if(MVAM_WITH_SIM AND NOT MVAM_WITH_SERVER)
  message(FATAL_ERROR "MVAM_WITH_SERVER=OFF needs MVAM_WITH_SIM=OFF too (evaluation's served rollouts use the client)")
endif()
# A folder of headers and libraries standing in for the Debian packages on a machine that has only PyTorch
# (scripts/gpu_check.sh assembles it here and carries it there): cmake/MvamKit.cmake says what it holds.
set(MVAM_DEPS_KIT "" CACHE PATH "dependency kit folder (scripts/gpu_check.sh); empty: the system's packages")

# ccache must tolerate precompiled headers, or every PCH user misses the cache.
find_program(CCACHE_PROGRAM ccache)
if(MVAM_USE_CCACHE AND CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env
      CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime
      ${CCACHE_PROGRAM})
endif()

list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(MvamDependencies)
include(MvamArea)

# Per-area static libraries; dependencies point one way (DESIGN.md, Layout) and
# the linker enforces it, because an area links only the areas it names.
mvam_area(core LIBS Torch::Torch spdlog::spdlog fmt::fmt nlohmann_json::nlohmann_json
          tomlplusplus::tomlplusplus ${CMAKE_DL_LIBS})
mvam_area(nn DEPS core)
# dist: c10d process groups for data-parallel training (dist/process_group.h): Gloo for CPU tensors (its headers
# come with libgloo-dev on Debian, inside the package with PyTorch's), NCCL for CUDA tensors with -DMVAM_WITH_NCCL=ON.
mvam_area(dist DEPS core)
find_path(MVAM_GLOO_INCLUDE_DIR gloo/config.h HINTS ${TORCH_INCLUDE_DIRS})
if(MVAM_GLOO_INCLUDE_DIR)
  target_compile_definitions(mvam_dist PRIVATE MVAM_HAVE_GLOO USE_C10D_GLOO)
  target_include_directories(mvam_dist SYSTEM PRIVATE ${MVAM_GLOO_INCLUDE_DIR})
else()
  message(STATUS "memoryvam: no gloo headers; multi-process CPU training is disabled")
endif()
option(MVAM_WITH_NCCL "Build the NCCL process group (needs a CUDA libtorch built with NCCL)" OFF)
set(MVAM_NCCL_ROOT "" CACHE PATH "folder with include/nccl.h and lib/libnccl.so* (PyTorch's pip wheels: nvidia.nccl)")
if(MVAM_WITH_NCCL)
  # ProcessGroupNCCL.hpp includes <nccl.h> and calls NCCL from inline code, and PyTorch's pip wheels keep both in
  # the nvidia-nccl package (site-packages/nvidia/nccl), not under torch/include.
  find_path(MVAM_NCCL_INCLUDE_DIR nccl.h HINTS ${MVAM_NCCL_ROOT}/include $ENV{NCCL_ROOT}/include
            PATHS /usr/local/cuda/include)
  find_library(MVAM_NCCL_LIBRARY NAMES nccl libnccl.so.2 HINTS ${MVAM_NCCL_ROOT}/lib $ENV{NCCL_ROOT}/lib
               PATHS /usr/local/cuda/lib64)
  if(NOT MVAM_NCCL_INCLUDE_DIR OR NOT MVAM_NCCL_LIBRARY)
    message(FATAL_ERROR "MVAM_WITH_NCCL=ON but nccl.h or libnccl was not found: set -DMVAM_NCCL_ROOT to the folder "
                        "holding include/nccl.h and lib/libnccl.so* (with PyTorch's pip wheels: python3 -c "
                        "'import nvidia.nccl; print(list(nvidia.nccl.__path__)[0])'), or build with -DMVAM_WITH_NCCL=OFF")
  endif()
  target_compile_definitions(mvam_dist PRIVATE USE_C10D_NCCL)
  target_include_directories(mvam_dist SYSTEM PRIVATE ${MVAM_NCCL_INCLUDE_DIR})
  target_link_libraries(mvam_dist PRIVATE ${MVAM_NCCL_LIBRARY})
endif()
# metrics: pure functions over tensors and episode records (SSIM/PSNR, LPIPS, FVD, stop ratio, completion timing),
# on core alone, so a user computes them on their own videos without the simulator or the policy.
mvam_area(metrics DEPS core)
mvam_area(memory DEPS nn)
mvam_area(diffusion DEPS nn)
mvam_area(backbone DEPS memory diffusion LIBS ZLIB::ZLIB)
mvam_area(policy DEPS backbone)
mvam_area(data DEPS core LIBS mvam::hdf5)
if(MVAM_WITH_SIM)
  mvam_area(sim NO_PCH DEPS core LIBS mujoco::mujoco mvam::gl mvam::av PNG::PNG)
  # collect: the scripted experts' demonstrations written as datasets, used by `memoryvam collect` and the pipeline.
  mvam_area(collect DEPS sim data)
endif()
mvam_area(train DEPS policy data dist)
# serve: the wire codec and the client library are libtorch-free libraries of their own, so a robot process links
# them without libtorch; the server itself is the area library over policy.
# eval's served rollouts (the example robot loop) use the client.
if(MVAM_WITH_SERVER)
  mvam_torch_free_library(mvam_serve_wire serve/wire LIBS msgpackc-cxx Boost::headers)
  mvam_torch_free_library(mvam_serve_client serve/client LIBS mvam_serve_wire)
endif()
if(MVAM_WITH_SIM)
  mvam_area(eval DEPS train sim collect metrics nn mvam::plot mvam_serve_client)
endif()
if(MVAM_WITH_SERVER)
  mvam_area(serve DEPS policy mvam_serve_client)
endif()

# The one library target users link: every area that has sources.
add_library(memoryvam INTERFACE)
foreach(area IN LISTS MVAM_AREAS)
  target_link_libraries(memoryvam INTERFACE mvam_${area})
endforeach()
add_library(memoryvam::memoryvam ALIAS memoryvam)

add_subdirectory(tools/memoryvam)

if(MVAM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MVAM_BUILD_BENCH)
  add_subdirectory(bench)
endif()
