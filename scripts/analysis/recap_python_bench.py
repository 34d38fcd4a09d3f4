#!/usr/bin/python3
"""Eager PyTorch timing of the Recap Compressor's full recompute, the reference figure for `memoryvam bench memory`.

Runs the independent implementation in scripts/golden/memory_golden.py (the one the C++ parity test matches to
1e-5) at the paper preset's sizes, batch 1, with random weights, and prints the median milliseconds per full
recompute for each history length. Same machine, same libtorch build (Debian's python3-torch), so the ratio to the
C++ figure is a statement about the C++ code path, not about the hardware.

  /usr/bin/python3 scripts/analysis/recap_python_bench.py [--repeats 20] [--history 1,50,200,600]
"""
import argparse
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "golden"))
import memory_golden as ref  # noqa: E402

PAPER = dict(d_clip=512, tokens_per_frame=1, num_queries=16, dim=384, num_layers=4, num_heads=8, head_dim=64,
             ffn_mult=4)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--history", default="1,50,200,600")
    args = ap.parse_args()
    ref.CFG.update(PAPER)
    torch.manual_seed(0)
    W = ref.recap_weights()
    print(f"torch {torch.__version__}, intra-op threads {torch.get_num_threads()}")
    print(" history    full ms")
    with torch.no_grad():
        for T in (int(t) for t in args.history.split(",")):
            emb = torch.randn(1, T, PAPER["tokens_per_frame"], PAPER["d_clip"])
            mask = torch.ones(1, T, dtype=torch.bool)
            index = torch.arange(T).unsqueeze(0)
            times = []
            for r in range(args.repeats + 1):
                t0 = time.perf_counter()
                ref.recap_forward(W, emb, mask, index)
                if r:
                    times.append((time.perf_counter() - t0) * 1e3)
            print(f"{T:8d} {statistics.median(times):10.3f}")


if __name__ == "__main__":
    main()
