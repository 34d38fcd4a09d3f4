#!/usr/bin/env bash
# Fuzzes the serve wire codec's decoders (tests/fuzz/serve_wire_fuzz.cpp) with libFuzzer under ASan + UBSan.
#   scripts/fuzz_serve_wire.sh [RUNS]      (default 1000000 inputs; needs clang-14 and libfuzzer-14-dev)
# Seeds: frames packed by scripts/msgpack_numpy.py (valid 8×8 observations, a reply, a metadata-like map).
# Exit status non-zero on any finding; the crashing input is left in build/fuzz/.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-1000000}
OUT=build/fuzz
mkdir -p "$OUT/corpus"
clang++-14 -std=c++17 -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
  -DMSGPACK_DEFAULT_API_VERSION=3 -Iinclude \
  tests/fuzz/serve_wire_fuzz.cpp src/serve/wire/*.cpp -o "$OUT/serve_wire_fuzz"
/usr/bin/python3 - "$OUT/corpus" <<'PY'
import os, sys
sys.path.insert(0, "scripts")
import numpy as np, msgpack_numpy
out = sys.argv[1]
img = (np.arange(8 * 8 * 3) % 256).astype(np.uint8).reshape(8, 8, 3)
frames = {
    "obs": {"observation/image": img, "observation/state": np.zeros(3, np.float32), "prompt": "p"},
    "obs_history": {"observation/image": img, "observation/state": np.ones(3), "prompt": "p", "infer": False,
                    "observation/history_image": np.stack([img, img]), "reset": np.bool_(True)},
    "reset": {"reset": True},
    "reply": {"actions": np.zeros((2, 7), np.float32), "completion": 0.5, "done": False, "stop_reason": "running",
              "step": 1, "observed": 1, "server_timing": {"infer_ms": 1.0}},
}
for name, frame in frames.items():
    open(os.path.join(out, name), "wb").write(msgpack_numpy.packb(frame))
PY
# -rss_limit_mb bounds memory per input; leaks are reported by ASan at exit (detect_leaks=1).
ASAN_OPTIONS=detect_leaks=1 nice -n 19 "$OUT/serve_wire_fuzz" -runs="$RUNS" -max_len=4096 -rss_limit_mb=1024 \
  -artifact_prefix="$OUT/" -print_final_stats=1 "$OUT/corpus"
