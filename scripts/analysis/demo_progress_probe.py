"""What predicts a repeated task's progress on demonstrations (docs/results.md, "second look").

For every frame of every demonstration of a dataset: the number of subgoals done so far (subgoal_progress), and
linear (ridge) probes from the frame's standardised history embedding (cur), the running mean of the history's
embeddings up to it (mean), and elapsed time (t, t^2). Every 5th demonstration is held out; the share of held-out
frames whose rounded prediction equals the progress is printed.

    /usr/bin/python3 scripts/analysis/demo_progress_probe.py runs/mm/data150/bowl_x3.hdf5
"""
import sys

import h5py
import numpy as np

from safetensors_np import load

path = sys.argv[1]
emb, _ = load(path[:-len(".hdf5")] + ".embeddings.safetensors")
f = h5py.File(path, "r")
names = sorted(f["data"].keys(), key=lambda s: int(s.split("_")[1]))
X = [emb[n].astype(np.float64) for n in names]
P = [f[f"data/{n}/subgoal_progress"][:] for n in names]
allx = np.concatenate(X)
mu, sd = allx.mean(0), allx.std(0) + 1e-8
y = np.concatenate(P).astype(np.float64)
held = np.concatenate([np.full(len(p), i % 5 == 4) for i, p in enumerate(P)])


def build(kind):
    rows = []
    for e in X:
        z = (e - mu) / sd
        tt = np.arange(len(z))[:, None] / 100.0
        parts = {"cur": z, "mean": np.cumsum(z, 0) / np.arange(1, len(z) + 1)[:, None],
                 "t": np.concatenate([tt, tt ** 2], 1)}
        rows.append(np.concatenate([parts[k] for k in kind], 1))
    return np.concatenate(rows)


print(f"held-out frames {held.sum()}, majority class {np.mean(y[held] == np.bincount(y[~held].astype(int)).argmax()):.3f}")
for kind in (["cur"], ["t"], ["cur", "t"], ["mean"], ["cur", "mean"], ["cur", "mean", "t"]):
    F = build(kind)
    F = np.concatenate([F - F[~held].mean(0), np.ones((len(F), 1))], 1)
    A = F[~held]
    w = np.linalg.solve(A.T @ A + np.eye(F.shape[1]), A.T @ y[~held])
    pred = np.round(F[held] @ w).clip(0, y.max())
    print(f"{'+'.join(kind):12s} held-out frames with the right progress {np.mean(pred == y[held]):.3f}")
