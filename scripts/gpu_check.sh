#!/usr/bin/env bash
# The GPU check (#18 item 6), in two halves:
#
#   bash scripts/gpu_check.sh kit     # here (Debian, after scripts/setup.sh): build/gpu-kit/, ≈ 30 MB, to carry
#   bash scripts/gpu_check.sh run     # on the GPU machine (PyTorch 2.x with CUDA, none of the Debian packages)
#
# `kit` gathers the Debian packages' stand-ins the libtorch-only configuration needs (header-only fmt / spdlog /
# toml++ / nlohmann-json / CLI11, zlib's header, HDF5's C library with the libraries it loads, GoogleTest's sources)
# and a small membench dataset made by `memoryvam collect`. `run` configures -DMVAM_WITH_SIM=OFF
# -DMVAM_WITH_SERVER=OFF -DMVAM_DEPS_KIT=build/gpu-kit against the machine's PyTorch, builds it, runs the model areas'
# tests (their GPU halves included), then times one Stage 1 and one Stage 2 step of the small and paper presets at
# batch 1, fp32 and bf16, with the peak GPU memory. Everything it prints goes into bench/README.md with the machine.
# Its output is also written to build/gpu-check/report.txt (and $OUT/report.txt when $OUT is set).
set -euo pipefail
cd "$(dirname "$0")/.."
KIT=build/gpu-kit
BUILD=${GPU_CHECK_BUILD:-build/gpu}   # another folder reuses an earlier build (a dry run here: build/gpu-local)

kit() {
  rm -rf "$KIT" && mkdir -p "$KIT/include/hdf5" "$KIT/lib" "$KIT/data"
  cp -r /usr/include/{fmt,spdlog,toml++,nlohmann,CLI} /usr/include/zlib.h /usr/include/zconf.h "$KIT/include/"
  cp -r /usr/include/hdf5/serial/. "$KIT/include/hdf5/"
  cp -r /usr/src/googletest "$KIT/googletest"
  # HDF5 and what it loads, less the C library's own parts (the GPU machine has its own glibc).
  local hdf5=/usr/lib/x86_64-linux-gnu/libhdf5_serial.so.103
  cp -L "$hdf5" "$KIT/lib/"
  ldd "$hdf5" | awk '/=> \// {print $3}' | grep -vE '/(libc|libm|libdl|libpthread|librt|libresolv|ld-linux[^/]*)\.so' |
    while read -r lib; do cp -L "$lib" "$KIT/lib/"; done
  cp -L /usr/lib/x86_64-linux-gnu/libz.so.1 "$KIT/lib/"
  # Two demonstrations of one task: the input of the step timings (bench train reads a dataset).
  ./build/release/bin/memoryvam collect --task bowl_plate --episodes 2 --out "$KIT/data/bowl_plate.hdf5"
  du -sh "$KIT"
  echo "carry $KIT (run(..., carry=[\"$KIT\"]), then: bash scripts/gpu_check.sh run"
}

run() {
  [ -d "$KIT" ] || { echo "gpu_check: no $KIT; make it here first with: bash scripts/gpu_check.sh kit" >&2; exit 2; }
  local report=build/gpu-check/report.txt
  mkdir -p build/gpu-check
  exec > >(tee "$report") 2>&1
  echo "== machine"
  date -u; uname -m; nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
  local py; py=$(command -v python3 || command -v python)
  "$py" -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda, "cxx11_abi",
torch.compiled_with_cxx11_abi(), "gpus", torch.cuda.device_count())'
  for tool in cmake ninja g++ c++; do printf '%s: %s\n' "$tool" "$(command -v $tool || echo missing)"; done
  local prefix; prefix=$("$py" -c 'import torch; print(torch.utils.cmake_prefix_path)')
  local gen=(); command -v ninja > /dev/null && gen=(-G Ninja)
  # NCCL's process group where this PyTorch has CUDA and NCCL (a dry run on a CPU-only machine has neither).
  local nccl; nccl=$("$py" -c 'import torch, torch.distributed as d
print("ON" if torch.cuda.is_available() and d.is_available() and d.is_nccl_available() else "OFF")')
  # Its header and library: pip wheels ship them as the nvidia-nccl package; without either, build without NCCL.
  local nccl_root; nccl_root=$("$py" -c 'import nvidia.nccl; print(list(nvidia.nccl.__path__)[0])' 2>/dev/null || true)
  if [ "$nccl" = ON ] && [ ! -f "$nccl_root/include/nccl.h" ] && [ ! -f /usr/include/nccl.h ] &&
     [ ! -f /usr/local/cuda/include/nccl.h ]; then
    echo "nccl: PyTorch has NCCL but nccl.h was not found (no nvidia.nccl package); building without NCCL"; nccl=OFF
  fi
  echo "nccl: $nccl${nccl_root:+ ($nccl_root)}"

  echo "== configure and build (libtorch-only, against $prefix)"
  local t0=$SECONDS
  cmake -S . -B "$BUILD" "${gen[@]}" -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$prefix" \
      -DMVAM_WITH_SIM=OFF -DMVAM_WITH_SERVER=OFF -DMVAM_BUILD_BENCH=OFF -DMVAM_USE_CCACHE=OFF \
      -DMVAM_WITH_NCCL="$nccl" -DMVAM_NCCL_ROOT="$nccl_root" -DMVAM_DEPS_KIT="$PWD/$KIT"
  local tests=(mvam_test_core mvam_test_nn mvam_test_memory mvam_test_diffusion mvam_test_backbone
               mvam_test_policy mvam_test_train mvam_test_dist)
  cmake --build "$BUILD" -j "$(nproc)" --target memoryvam_cli "${tests[@]}"
  echo "build: $((SECONDS - t0)) s"

  export LD_LIBRARY_PATH="$PWD/$KIT/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  echo "== model areas' tests (GPU halves run where CUDA is seen)"
  local failed=0
  for t in "${tests[@]}"; do
    if timeout 300 "$BUILD/tests/$t" --gtest_brief=1 > "build/gpu-check/$t.log" 2>&1; then
      echo "$t: passed ($(grep -c '^\[  SKIPPED' "build/gpu-check/$t.log" || true) skip lines)"
    else
      echo "$t: FAILED"; tail -30 "build/gpu-check/$t.log"; failed=1
    fi
  done

  echo "== one Stage 1 and one Stage 2 step at batch 1 (ms per step, peak GPU memory)"
  local cli=$BUILD/bin/memoryvam
  for preset in small paper; do
    for precision in fp32 bf16; do
      echo "-- $preset, $precision"
      # Peak GPU memory of the process (CUDA context included), sampled every 100 ms by nvidia-smi.
      nvidia-smi --query-compute-apps=used_memory --format=csv,noheader,nounits -lms 100 > build/gpu-check/mem.txt &
      local smi=$!
      timeout 240 "$cli" bench train --preset "$preset" --data "$KIT/data" --steps 3 --threads 1 \
          --set 'run.device="cuda"' --set "train.precision=\"$precision\"" \
          --set stage1.batch_size=1 --set stage2.batch_size=1 || echo "bench train $preset $precision: FAILED"
      kill $smi 2> /dev/null || true
      echo "peak GPU memory: $(sort -n build/gpu-check/mem.txt | tail -1) MiB"
    done
  done
  "$cli" bench policy --set 'run.device="cuda"' --calls 30 || echo "bench policy on cuda: FAILED"
  "$cli" bench policy --set 'run.device="cuda"' --set 'run.backbone="dit"' --calls 30 || echo "bench policy dit on cuda: FAILED"
  "$cli" bench memory --preset paper --set 'run.device="cuda"' --repeats 20 || echo "bench memory on cuda: FAILED"
  if [ -n "${OUT:-}" ]; then cp "$report" build/gpu-check/*.log "$OUT/" 2> /dev/null || true; fi
  exit $failed
}

case "${1:-}" in
  kit) kit ;;
  run) run ;;
  *) echo "usage: bash scripts/gpu_check.sh kit|run (see the comment at the top)" >&2; exit 2 ;;
esac
