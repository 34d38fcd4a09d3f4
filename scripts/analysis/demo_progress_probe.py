"""What predicts a repeated task's progress on demonstrations (docs/results.md, "second look" and "Demonstrations at
varied rhythms").

For every frame of every demonstration of a dataset (every 5th demonstration held out), ridge probes:
- of the gripper's height and finger opening from the frame's standardised history embedding (held-out R^2: does
  the frame show the task's events?);
- of the number of subgoals done so far (subgoal_progress) from the frame's embedding (cur), the running mean of
  the history's embeddings up to it (mean, what attention averages), elapsed time (t, t^2), and the cumulative
  ascent of the height read from each frame (ascent: a sum of rising edges, which counts lifts at any rhythm).
  The share of held-out frames whose rounded prediction equals the progress is printed.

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
Z = [(e - mu) / sd for e in X]
y = np.concatenate(P).astype(np.float64)
held = np.concatenate([np.full(len(p), i % 5 == 4) for i, p in enumerate(P)])


def ridge(F, target):
    """Fits on the training demonstrations (features centred on them, ridge 1), predicts every frame."""
    F = np.concatenate([F - F[~held].mean(0), np.ones((len(F), 1))], 1)
    A = F[~held]
    w = np.linalg.solve(A.T @ A + np.eye(F.shape[1]), A.T @ target[~held])
    return F @ w


# The events: what the frame embedding says of the gripper.
frames = np.concatenate(Z)
height = np.concatenate([f[f"data/{n}/obs/ee_pos"][:, 2] for n in names])
finger = np.concatenate([f[f"data/{n}/obs/gripper_states"][:, 0] for n in names])
for name, target in (("gripper height", height), ("finger opening", finger)):
    r = ridge(frames, target) - target
    print(f"{name}: held-out R^2 from the frame embedding {1 - (r[held] ** 2).mean() / target[held].var():.3f}")
height_read = ridge(frames, height)
starts = np.cumsum([0] + [len(z) for z in Z])


def build(kind):
    rows = []
    for i, z in enumerate(Z):
        tt = np.arange(len(z))[:, None] / 100.0
        h = height_read[starts[i]:starts[i + 1]]
        parts = {"cur": z, "mean": np.cumsum(z, 0) / np.arange(1, len(z) + 1)[:, None],
                 "t": np.concatenate([tt, tt ** 2], 1),
                 "ascent": 10.0 * np.cumsum(np.maximum(np.diff(h, prepend=h[0]), 0.0))[:, None]}
        rows.append(np.concatenate([parts[k] for k in kind], 1))
    return np.concatenate(rows)


print(f"held-out frames {held.sum()}, majority class {np.mean(y[held] == np.bincount(y[~held].astype(int)).argmax()):.3f}")
for kind in (["cur"], ["t"], ["cur", "t"], ["mean"], ["cur", "mean"], ["cur", "mean", "t"], ["ascent"],
             ["cur", "ascent"]):
    pred = np.round(ridge(build(kind), y)[held]).clip(0, y.max())
    print(f"{'+'.join(kind):12s} held-out frames with the right progress {np.mean(pred == y[held]):.3f}")
