"""Do a repeated task's frames show its events, and which readout of the history counts them without the clock?
(docs/results.md, "Demonstrations at varied rhythms").

For every frame of every demonstration of a dataset (every 5th demonstration held out), ridge probes from the
frame's standardised history embedding to the gripper's height and finger opening (held-out R^2), then probes of
the number of subgoals done so far from: elapsed time (t, t^2); the frame and the running mean of the history
(an attention-like average, cur+mean), with time added (cur+mean+t); and the cumulative ascent of the height read
from each frame (a sum of rising edges, which counts lifts at any rhythm: ascent, cur+ascent). Prints the share of
held-out frames whose rounded prediction equals the progress.

    /usr/bin/python3 scripts/analysis/count_probe.py runs/pause/s/data/bowl_x3.hdf5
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
height = [f[f"data/{n}/obs/ee_pos"][:, 2] for n in names]
finger = [f[f"data/{n}/obs/gripper_states"][:, 0] for n in names]
progress = np.concatenate([f[f"data/{n}/subgoal_progress"][:] for n in names]).astype(np.float64)
allx = np.concatenate(X)
mu, sd = allx.mean(0), allx.std(0) + 1e-8
S = [(x - mu) / sd for x in X]
held = np.concatenate([np.full(len(s), i % 5 == 4) for i, s in enumerate(S)])
starts = np.cumsum([0] + [len(s) for s in S])


def ridge(A, y, lam=1.0):
    """Fits on the training demonstrations, predicts every frame."""
    A = np.concatenate([A, np.ones((len(A), 1))], 1)
    w = np.linalg.solve(A[~held].T @ A[~held] + lam * np.eye(A.shape[1]), A[~held].T @ y[~held])
    return A @ w


# The events: what the frame embedding says of the gripper.
frames = np.concatenate(S)
for name, ys in [("gripper height", height), ("finger opening", finger)]:
    y = np.concatenate(ys)
    p = ridge(frames, y)
    print(f"{name}: held-out R^2 from the frame embedding {1 - ((p - y)[held] ** 2).mean() / y[held].var():.3f}")

# The readouts of the history, per frame.
height_read = ridge(frames, np.concatenate(height))
parts = {"cur": [], "mean": [], "t": [], "ascent": []}
for i, s in enumerate(S):
    n = np.arange(1, len(s) + 1)[:, None]
    h = height_read[starts[i]:starts[i + 1]]
    parts["cur"].append(s)
    parts["mean"].append(np.cumsum(s, 0) / n)
    parts["t"].append(np.concatenate([n / 100.0, (n / 100.0) ** 2], 1))
    parts["ascent"].append(10.0 * np.cumsum(np.maximum(np.diff(h, prepend=h[0]), 0.0))[:, None])
parts = {k: np.concatenate(v) for k, v in parts.items()}
for kind in [["t"], ["cur", "mean"], ["cur", "mean", "t"], ["ascent"], ["cur", "ascent"]]:
    p = ridge(np.concatenate([parts[k] for k in kind], 1), progress)
    print(f"{'+'.join(kind):12s} held-out frames with the right progress {np.mean(np.round(p[held]) == progress[held]):.3f}")
