#!/usr/bin/env bash
# The policy server's throughput for several builds of memoryvam, alternating, two rounds:
#
#   bash scripts/analysis/serve_before_after.sh /abs/path/BIN_A /abs/path/BIN_B ...
#
# For each binary (run from its own source tree): `serve` on the shipped full checkpoint at its defaults, then
# `eval-served` with 4 clients (each its own membench environment on the same cores), 80 bowl_plate episodes of at
# most 100 steps. Prints each run's frames/s and round trips; bench/README.md holds the figures.
set -euo pipefail
out_file=$(mktemp) err_file=$(mktemp)
trap 'rm -f "$out_file" "$err_file"' EXIT
for r in 1 2; do
for bin in "$@"; do
  tree=$(cd "$(dirname "$bin")/../../.." && pwd)
  cd "$tree"
  "$bin" serve --checkpoint models/membench/full.safetensors --port 0 > "$out_file" 2>"$err_file" &
  pid=$!
  for i in $(seq 1 100); do grep -q listening "$out_file" 2>/dev/null && break; sleep 0.2; done
  port=$(sed -n 's/listening on [^:]*:\([0-9]*\).*/\1/p' "$out_file")
  out=$("$bin" eval-served --port "$port" --tasks bowl_plate --episodes 80 --clients 4 --max-steps 100 2>&1 |
        grep -E "frames in|round trip" | tr '\n' ' ')
  kill -TERM $pid; wait $pid || true
  echo "round $r $tree: $out"
done; done
