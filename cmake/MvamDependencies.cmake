# Every package here is a Debian package installed by scripts/setup.sh (or, with MVAM_DEPS_KIT, its stand-in).
find_package(Torch REQUIRED)
if(NOT TARGET Torch::Torch)
  add_library(Torch::Torch INTERFACE IMPORTED)
  target_link_libraries(Torch::Torch INTERFACE ${TORCH_LIBRARIES})
  target_include_directories(Torch::Torch INTERFACE ${TORCH_INCLUDE_DIRS})
endif()
if(MVAM_DEPS_KIT)
  include(MvamKit)
else()
  find_package(fmt REQUIRED)
  find_package(spdlog REQUIRED)
  find_package(nlohmann_json REQUIRED)
  find_package(tomlplusplus REQUIRED)
  find_package(CLI11 REQUIRED)
  # zlib reads OpenAI's gzipped CLIP merges file (bpe_simple_vocab_16e6.txt.gz); libpng depends on it anyway.
  find_package(ZLIB REQUIRED)
  # HDF5's C API; its compile definitions stay private to the data area.
  find_package(HDF5 REQUIRED COMPONENTS C)
  add_library(mvam::hdf5 INTERFACE IMPORTED)
  target_include_directories(mvam::hdf5 INTERFACE ${HDF5_INCLUDE_DIRS})
  target_link_libraries(mvam::hdf5 INTERFACE ${HDF5_C_LIBRARIES})
  if(MVAM_BUILD_TESTS)
    find_package(GTest REQUIRED)
  endif()
endif()
if(MVAM_WITH_SIM)
  find_package(mujoco REQUIRED)
  find_package(PNG REQUIRED)
endif()
find_package(Threads REQUIRED)

# The simulator's and the reports' libraries (MVAM_WITH_SIM).
if(MVAM_WITH_SIM)
  find_package(PkgConfig REQUIRED)
  # Headless GL: EGL surfaceless (preferred) and OSMesa (fallback); MuJoCo loads GL functions itself.
  pkg_check_modules(EGL REQUIRED IMPORTED_TARGET egl)
  pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)
  add_library(mvam::gl INTERFACE IMPORTED)
  target_link_libraries(mvam::gl INTERFACE PkgConfig::EGL PkgConfig::OSMESA)

  # MP4 writing through FFmpeg's libraries.
  pkg_check_modules(AV REQUIRED IMPORTED_TARGET libavcodec libavformat libavutil libswscale)
  add_library(mvam::av INTERFACE IMPORTED)
  target_link_libraries(mvam::av INTERFACE PkgConfig::AV)

  # PNG plots through PLplot's C API (cairo driver).
  pkg_check_modules(PLPLOT REQUIRED IMPORTED_TARGET plplot)
  add_library(mvam::plot INTERFACE IMPORTED)
  target_link_libraries(mvam::plot INTERFACE PkgConfig::PLPLOT)
endif()

if(MVAM_BUILD_BENCH)
  find_package(benchmark REQUIRED)
endif()

# The policy server: Boost.Beast / Asio (header-only) and msgpack-cxx (header-only; its config is named msgpack).
if(MVAM_WITH_SERVER)
  find_package(Boost 1.74 REQUIRED)
  find_package(msgpack CONFIG REQUIRED)
endif()
