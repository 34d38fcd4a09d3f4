#!/usr/bin/env bash
# Fuzzes the readers of outside files with libFuzzer under ASan + UBSan (Debian's clang-14, libfuzzer-14-dev):
# the safetensors reader (checkpoints, caches, CLIP weights), the TOML config reader, and the HDF5 episode reader.
#   scripts/fuzz_readers.sh [RUNS] [TARGET...]     (default 1000000 inputs each; targets safetensors config hdf5)
# Seeds are real files the project writes (presets, a checkpoint-like safetensors file, a membench-layout dataset).
# The HDF5 reader runs at ≈ 250 inputs/s here (every input is a file HDF5 opens), so give it fewer RUNS.
# Exit status non-zero on any finding; the crashing input is left in build/fuzz/<target>-crash-*.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-1000000}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=(safetensors config hdf5)
OUT=build/fuzz
mkdir -p "$OUT"
FLAGS=(-std=c++17 -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
       -D_GLIBCXX_USE_CXX11_ABI=1 -DTOML_HEADER_ONLY=0 -DTOML_SHARED_LIB=1 -DSPDLOG_COMPILED_LIB
       -DSPDLOG_FMT_EXTERNAL -DSPDLOG_SHARED_LIB -DFMT_SHARED -DMVAM_SOURCE_DIR="\"$PWD\""
       -Iinclude -isystem /usr/include/torch/csrc/api/include -isystem /usr/include/hdf5/serial)
LIBS=(-ltorch -ltorch_cpu -lc10 -ltomlplusplus -lspdlog -lfmt -L/usr/lib/x86_64-linux-gnu/hdf5/serial -lhdf5)
CORE=(src/core/atomic_file.cpp src/core/regular_file.cpp src/core/temp_path.cpp src/core/shape.cpp src/core/child_deadline.cpp)
declare -A SOURCES=(
  [safetensors]="src/core/safetensors.cpp"
  [config]="src/core/config.cpp"
  [hdf5]="src/data/hdf5_dataset.cpp src/data/episode.cpp"
)
# Inputs up to the size of the seeds: a small HDF5 dataset is ≈ 50 KB.
declare -A MAX_LEN=([safetensors]=8192 [config]=8192 [hdf5]=65536)
seed_corpus() {
  local target=$1 dir=$OUT/$1-corpus
  mkdir -p "$dir"
  case $target in
    config) cp configs/*.toml "$dir/" ;;
    safetensors) cp tests/data/golden/clip/clip_golden.safetensors tests/data/golden/memory/memory_golden.safetensors "$dir/" ;;
    hdf5) /usr/bin/python3 scripts/make_libero_fixture.py "$dir/libero.hdf5" >/dev/null ;;
  esac
}
for t in "${TARGETS[@]}"; do
  echo "== $t: building"
  # shellcheck disable=SC2086
  nice -n 19 clang++-14 "${FLAGS[@]}" "tests/fuzz/${t}_fuzz.cpp" ${SOURCES[$t]} "${CORE[@]}" "${LIBS[@]}" \
    -Wl,-rpath,/usr/lib/x86_64-linux-gnu/hdf5/serial -o "$OUT/${t}_fuzz"
  seed_corpus "$t"
  echo "== $t: $RUNS inputs"
  # -rss_limit_mb bounds memory per input; ASan reports leaks at exit (detect_leaks=1). libhdf5's metadata cache
  # mallocs sizes read from the file (0x59…b0 seen): glibc returns NULL and HDF5 reports an error, which the
  # reader turns into a one-line error (checked with the release build), but ASan aborts unless told to return NULL.
  asan=detect_leaks=1
  [ "$t" = hdf5 ] && asan=$asan:allocator_may_return_null=1:fast_unwind_on_malloc=0  # full stacks for the suppressions
  # libhdf5's own leaks on corrupt files (scripts/fuzz_hdf5_lsan.supp says which and why).
  lsan=""
  [ "$t" = hdf5 ] && lsan=suppressions=$PWD/scripts/fuzz_hdf5_lsan.supp
  LSAN_OPTIONS=$lsan ASAN_OPTIONS=$asan nice -n 19 "$OUT/${t}_fuzz" -runs="$RUNS" -max_len="${MAX_LEN[$t]}" -rss_limit_mb=2048 \
    -timeout=10 -artifact_prefix="$OUT/$t-" -print_final_stats=1 "$OUT/$t-corpus"
done
