#!/usr/bin/env bash
# #20's figures for two builds of memoryvam, alternating in one run so both see the same machine state:
#
#   bash scripts/analysis/inference_before_after.sh BEFORE_BIN AFTER_BIN [ROUNDS]
#
# Each round runs, for each binary in turn: bench policy (small preset, UNet and DiT, 1 and 8 environments) and
# bench memory (paper preset), all with each binary's default threads. Prints one line per run; the medians of
# the rounds go into bench/README.md. Run each binary from its own source tree (presets are read from ./configs).
set -euo pipefail
before=$1 after=$2 rounds=${3:-2}
tree() { (cd "$(dirname "$1")/../../.." && pwd); }   # <tree>/build/release/bin/memoryvam → <tree>
policy() {  # binary backbone envs
  (cd "$(tree "$1")" && "$1" bench policy --calls 40 --envs "$3" --set "run.backbone=\"$2\"" --json) |
    /usr/bin/python3 -c 'import json,sys; d=json.load(sys.stdin); m=d["median_ms"]
p99 = " p99 %.2f" % d["p99_call_ms"] if "p99_call_ms" in d else ""
print("total %.2f (p90 %.2f%s) | preprocess %.2f | frame enc %.2f | memory %.2f | backbone %.2f | action %.2f | gate %.2f | postprocess %.2f | observe-only %.2f" % (
    m["total"], d["p90_call_ms"], p99, m["preprocess"], m["frame_encoder"], m["memory"], m["backbone"], m["action"],
    m["gate"], m["postprocess"], d["median_observe_ms"]))'
}
memory() {  # binary
  (cd "$(tree "$1")" && "$1" bench memory --preset paper --repeats 20 --json) |
    /usr/bin/python3 -c 'import json,sys; d=json.load(sys.stdin)
rows=d["rows"] if isinstance(d,dict) and "rows" in d else d
for r in rows:
    if r.get("history")==600: print("T=600 full %.2f ms, streaming %.2f ms" % (r["full_ms"], r["stream_ms"]))'
}
for r in $(seq 1 "$rounds"); do
  for bin in "$before" "$after"; do
    name=$([ "$bin" = "$before" ] && echo before || echo after)
    for bb in unet dit; do
      for envs in 1 8; do echo "round $r $name $bb ${envs} env: $(policy "$bin" "$bb" "$envs")"; done
    done
    echo "round $r $name recap: $(memory "$bin")"
  done
done
