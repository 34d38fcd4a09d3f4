#!/usr/bin/env bash
# Installs every Debian package memoryvam needs. Idempotent: quiet and fast when nothing is missing.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build ccache pkg-config git
  # tensors + fast BLAS (without libopenblas0-pthread libtorch falls back to the ~20x slower reference BLAS)
  libtorch-dev libopenblas0-pthread libgloo-dev
  # physics + headless rendering (EGL surfaceless and OSMesa on Mesa llvmpipe)
  libmujoco-dev libegl-dev libegl-mesa0 libgl1-mesa-dri libosmesa6-dev
  # datasets, CLI, config, logging
  libhdf5-dev libcli11-dev libtomlplusplus-dev nlohmann-json3-dev libspdlog-dev libfmt-dev
  # images, video, plots
  libpng-dev zlib1g-dev libavcodec-dev libavformat-dev libswscale-dev libavutil-dev libplplot-dev plplot-driver-cairo
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # policy server (Boost.Beast / Asio, msgpack codec) and its Python client and tests (websockets 10.x asyncio API)
  libboost-dev libmsgpack-cxx-dev python3-websockets python3-msgpack
  # the release preset's compiler (clang 14 builds this tree several times faster than GCC here, bench/README.md),
  # also the fuzzers' (scripts/fuzz_serve_wire.sh, scripts/fuzz_readers.sh)
  clang-14 libfuzzer-14-dev
  # reference scripts (Debian's /usr/bin/python3; regex + PIL for the CLIP golden, scripts/golden/clip_golden.py)
  python3 python3-numpy python3-h5py python3-torch python3-regex python3-pil
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "setup: installing ${#missing[@]} missing package(s): ${missing[*]}"
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "setup: done"
