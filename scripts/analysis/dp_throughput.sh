#!/usr/bin/env bash
# Data-parallel training throughput on this machine (#18): Stage 2 samples/s at the small preset for
#   1 rank × 1 thread, 1 rank × 2 threads (OMP_NUM_THREADS and OPENBLAS_NUM_THREADS) and 2 ranks × 1 thread (--nproc 2),
# all at the same global batch, in interleaved rounds, with the share of the 2-rank loop spent in collectives.
#   scripts/analysis/dp_throughput.sh [STEPS=30] [ROUNDS=2] [VARIANTS="full none"]
# Inputs are made once under $MVAM_DP_DIR (default /tmp/mvam_dp): 8 bowl_plate demos, their embedding cache, a
# 20-step autoencoder and a 4-step Stage 1 (throughput does not depend on how trained the weights are).
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=build/release/bin/memoryvam
W=${MVAM_DP_DIR:-/tmp/mvam_dp}
STEPS=${1:-30}
ROUNDS=${2:-2}
VARIANTS=${3:-"full none"}
BATCH=16  # small preset's stage2.batch_size: the global batch of every configuration
mkdir -p "$W/data"
[ -f "$W/data/bowl.hdf5" ] || $BIN collect --task bowl_plate --episodes 8 --out "$W/data/bowl.hdf5"
$BIN embed --data "$W/data" >/dev/null
[ -f "$W/ae/autoencoder.safetensors" ] || $BIN train autoencoder --data "$W/data" --max-steps 20 --out "$W/ae" >/dev/null
$BIN train stage1 --data "$W/data" --autoencoder "$W/ae/autoencoder.safetensors" --set stage1.memoryless_steps=2 \
  --max-steps 4 --out "$W/s1" >/dev/null

# One Stage 2 run from scratch; prints "samples/s steps/s comm_share" from its last metrics line (the loop alone: data
# loading and the feature cache are before the loop's clock starts).
run() {
  local variant=$1 label=$2 out=$W/s2_$1_$2
  shift 2
  rm -rf "$out"
  "$@" $BIN train stage2 --data "$W/data" --stage1 "$W/s1" --variant "$variant" --max-steps "$STEPS" \
    --set stage2.log_every="$STEPS" --set stage2.probe_every=0 --set stage2.checkpoint_every="$STEPS" \
    --out "$out" "${EXTRA[@]}" >/dev/null 2>"$out.err" || { cat "$out.err"; exit 1; }
  /usr/bin/python3 -c "import json,sys; m=json.loads(open(sys.argv[1]).read().splitlines()[-1]); \
print(f\"{m['samples_per_s']:.3f} {m['samples_per_s'] / $BATCH:.4f} {m.get('comm_share', 0):.3f}\")" "$out/metrics.jsonl"
}
echo "variant round config samples_per_s steps_per_s comm_share"
for r in $(seq 1 "$ROUNDS"); do
  for v in $VARIANTS; do
    EXTRA=(--set stage2.batch_size=$BATCH)
    echo "$v $r 1x1 $(run "$v" one_x1 env OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1)"
    echo "$v $r 1x2 $(run "$v" one_x2 env OMP_NUM_THREADS=2 OPENBLAS_NUM_THREADS=2)"
    EXTRA=(--set stage2.batch_size=$((BATCH / 2)) --nproc 2)
    echo "$v $r 2x1 $(run "$v" two_x1 env)"
  done
done
