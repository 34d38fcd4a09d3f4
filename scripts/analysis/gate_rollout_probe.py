"""What the Cue Gate's inputs tell about task completion in closed loop (docs/results.md, "second look").

Reads the rollouts.safetensors written by `memoryvam train gate` and prints, per task, how often the rollouts
complete and for how many replans they stay complete; then fits logistic probes (every 5th episode of a task held
out, as the refinement does) on the gate's inputs — pooled backbone features (vis), pooled G (mem), G flattened
(memfull), the instruction (lang) — and scores each probe as the gate would be scored: success of the first replan
with p >= tau, tau chosen on the held-out episodes.

    /usr/bin/python3 scripts/analysis/gate_rollout_probe.py runs/mm/gate_full8k/rollouts.safetensors

Files that record the subgoals done per row (since 2026-12-22) also get probes of that count.
"""
import json
import sys

import numpy as np

from safetensors_np import load

t, meta = load(sys.argv[1])
eps = json.loads(meta["episodes"])
ep = t["episode"]
complete = t["complete"].astype(bool)
tasks = sorted({e["task"] for e in eps})
val = np.array([sum(1 for j in range(i) if eps[j]["task"] == eps[i]["task"]) % 5 == 4 for i in range(len(eps))])
is_val = val[ep]

for task in tasks:
    ids = [i for i, e in enumerate(eps) if e["task"] == task]
    windows = [complete[ep == i].sum() for i in ids if complete[ep == i].any()]
    print(f"{task:14s} episodes {len(ids)}  replans/episode {np.mean([np.sum(ep == i) for i in ids]):.1f}  "
          f"ever complete {np.mean([complete[ep == i].any() for i in ids]):.2f}  "
          f"complete replans/episode (when complete) {np.mean(windows) if windows else 0:.1f}")

p_pos = complete[~is_val].mean()
print(f"held-out rows {is_val.sum()}, complete share {p_pos:.3f}, "
      f"base-rate BCE {-(p_pos * np.log(p_pos) + (1 - p_pos) * np.log(1 - p_pos)):.3f}")


def features(kind):
    mem, mask = t["memory"], t["memory_mask"].astype(np.float32)[..., None]
    parts = {"vis": t["vis"], "mem": (mem * mask).sum(1) / np.maximum(mask.sum(1), 1),
             "memfull": mem.reshape(len(mem), -1), "lang": t["lang"]}
    return np.concatenate([parts[k] for k in kind], 1)


def probe(kind, l2=1e-2, iters=300):
    X = features(kind)
    mu, sd = X[~is_val].mean(0), X[~is_val].std(0) + 1e-6
    X = np.concatenate([(X - mu) / sd, np.ones((len(X), 1))], 1)
    y = complete.astype(np.float64)
    w, m, v = np.zeros(X.shape[1]), np.zeros(X.shape[1]), np.zeros(X.shape[1])
    for _ in range(iters):  # Adam on the L2-regularised logistic loss
        p = 1 / (1 + np.exp(-X[~is_val] @ w))
        g = X[~is_val].T @ (p - y[~is_val]) / (~is_val).sum() + l2 * w
        m, v = 0.9 * m + 0.1 * g, 0.999 * v + 0.001 * g * g
        w -= 0.05 * m / (np.sqrt(v) + 1e-8)
    p = 1 / (1 + np.exp(-X @ w))
    bce = -np.mean(y[is_val] * np.log(p[is_val] + 1e-9) + (1 - y[is_val]) * np.log(1 - p[is_val] + 1e-9))
    best = None
    for tau in np.arange(0.05, 1.0, 0.05):
        score = {}
        for task in tasks:
            ids = [i for i, e in enumerate(eps) if e["task"] == task and val[i]]
            ok = 0
            for i in ids:
                rows = np.where(ep == i)[0]
                fired = rows[p[rows] >= tau]
                ok += complete[fired[0]] if len(fired) else eps[i]["success_at_end"]
            score[task] = ok / len(ids)
        if best is None or np.mean(list(score.values())) > np.mean(list(best[1].values())):
            best = (tau, score)
    print(f"probe {'+'.join(kind):18s} held-out BCE {bce:.3f}  best tau {best[0]:.2f}  success " +
          " ".join(f"{k} {100 * s:.0f}" for k, s in best[1].items()))


for kind in (["vis"], ["mem"], ["memfull"], ["vis", "mem", "lang"], ["vis", "memfull", "lang"]):
    probe(kind)


# How many subgoals had counted, from the same inputs (files that record it): ridge probes of the count, rounded,
# against elapsed time (the replan's index in its episode) alone and with the memory.
if "subgoals" in t and (t["subgoals"] >= 0).all():
    count = t["subgoals"].astype(np.float64)
    replan = np.zeros(len(ep))
    for i in range(len(eps)):
        rows = np.where(ep == i)[0]
        replan[rows] = np.arange(len(rows))
    extra = {"time": np.stack([replan / 10.0, (replan / 10.0) ** 2], 1)}
    majority = np.bincount(count[~is_val].astype(int)).argmax()
    print(f"subgoal count: held-out rows {is_val.sum()}, majority class right on {np.mean(count[is_val] == majority):.3f}")
    for kind in (["time"], ["vis"], ["mem"], ["memfull"], ["memfull", "time"], ["vis", "memfull", "lang"]):
        X = np.concatenate([extra[k] if k in extra else features([k]) for k in kind], 1)
        mu, sd = X[~is_val].mean(0), X[~is_val].std(0) + 1e-6
        X = np.concatenate([(X - mu) / sd, np.ones((len(X), 1))], 1)
        w = np.linalg.solve(X[~is_val].T @ X[~is_val] + 1.0 * np.eye(X.shape[1]), X[~is_val].T @ count[~is_val])
        right = np.mean(np.clip(np.round(X[is_val] @ w), 0, count.max()) == count[is_val])
        print(f"count probe {'+'.join(kind):18s} held-out rows with the right count {right:.3f}")
