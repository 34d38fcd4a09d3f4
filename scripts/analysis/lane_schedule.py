#!/usr/bin/env python3
"""What a reproduce's lane phases would take on W workers that take the next phase whose inputs are done, from
either backbone (list scheduling, longest remaining path first), against the two lanes by backbone that ran.

    /usr/bin/python3 scripts/analysis/lane_schedule.py runs/reproduce_lanes/report/phases.json [--workers 2]

Reads the measured wall time of every phase of a finished reproduce (phases.json) and the dependencies
src/eval/pipeline.cpp gives them. A lower bound of what a phase-level scheduler could do with the same phase
times; a phase run beside another may run slower or faster than it did in its lane."""
import argparse
import json


def deps(name, names):
    parts = name.split("/")
    kind, b = parts[0], parts[1]
    if kind == "stage1":
        return [] if "_" not in b else ["stage1/" + b.split("_")[0]]
    if kind == "video":
        return ["stage1/" + b]
    if kind in ("stage2", "eval", "gate"):
        v = parts[2]
        if kind != "stage2":
            return ["stage2/%s/%s" % (b, "full" if v == "full_shuffled" else v)]
        if v in ("none", "pathway2"):
            own = "stage1/%s_none" % b
            return [own if own in names else "stage1/" + b]
        if v == "full_norecon":
            return ["stage1/%s_norecon" % b]
        return ["stage1/" + b]
    raise ValueError(name)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("phases")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    rows = json.load(open(a.phases))
    lane = {r["name"]: r["wall_s"] for r in rows if r.get("lane")}
    shared = sum(r["wall_s"] for r in rows if not r.get("lane"))
    names = set(lane)
    d = {n: deps(n, names) for n in names}
    children = {n: [m for m in names if n in d[m]] for n in names}
    memo = {}

    def path(n):  # longest remaining chain from n, itself included
        if n not in memo:
            memo[n] = lane[n] + max((path(c) for c in children[n]), default=0.0)
        return memo[n]

    free = [0.0] * a.workers
    finish = {}
    todo = set(names)
    while todo:
        ready = [n for n in todo if all(p in finish for p in d[n])]
        # The worker that frees first takes the ready phase with the longest chain ahead of it.
        w = min(range(a.workers), key=lambda i: free[i])
        n = max(ready, key=lambda m: (path(m), m))
        start = max(free[w], max((finish[p] for p in d[n]), default=0.0))
        finish[n] = start + lane[n]
        free[w] = finish[n]
        todo.remove(n)
    by_lane = {}
    for r in rows:
        if r.get("lane"):
            by_lane[r["lane"]] = by_lane.get(r["lane"], 0.0) + r["wall_s"]
    work = sum(lane.values())
    critical = max(path(n) for n in names if not d[n])
    fmt = lambda s: "%d h %02d min" % (s // 3600, (s % 3600) // 60)
    print("shared phases: %s; lane phases: %s of work, critical path %s" % (fmt(shared), fmt(work), fmt(critical)))
    print("lanes by backbone (as run): " + ", ".join("%s %s" % (k, fmt(v)) for k, v in sorted(by_lane.items())) +
          "; wall %s" % fmt(shared + max(by_lane.values())))
    print("%d workers taking phases from either backbone: wall %s" % (a.workers, fmt(shared + max(finish.values()))))


if __name__ == "__main__":
    main()
