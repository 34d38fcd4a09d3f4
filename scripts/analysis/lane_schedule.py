#!/usr/bin/env python3
"""What a reproduce's lane phases would take on W workers that take the next phase whose inputs are done, from
either backbone, against the two lanes by backbone that ran: in the pipeline's own order, and longest remaining
chain first (which needs the phases' times in advance).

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

    def schedule(rank):  # workers take, when free, the ready phase that ranks first; else wait for a finish
        free, finish, todo = [0.0] * a.workers, {}, set(names)
        while todo:
            w = min(range(a.workers), key=lambda i: free[i])
            ready = [n for n in todo if all(p in finish and finish[p] <= free[w] for p in d[n])]
            if not ready:
                free[w] = min(f for f in finish.values() if f > free[w])
                continue
            n = min(ready, key=rank)
            finish[n] = free[w] + lane[n]
            free[w] = finish[n]
            todo.remove(n)
        return max(finish.values())

    # The order the pipeline's workers use: backbones in plan order, each one's Stage 1 runs, Stage 2 runs, held-out
    # video, evaluations, gate replays (long chains first without knowing the phases' times).
    kinds = ["stage1", "stage2", "video", "eval", "gate"]
    backbones = []
    for r in rows:
        if r.get("lane") and r["name"].split("/")[1].split("_")[0] not in backbones:
            backbones.append(r["name"].split("/")[1].split("_")[0])
    listed = [r["name"] for r in rows if r.get("lane")]
    static = lambda n: (backbones.index(n.split("/")[1].split("_")[0]), kinds.index(n.split("/")[0]), listed.index(n))
    longest = lambda n: (-path(n), n)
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
    print("%d workers taking phases from either backbone, pipeline order: wall %s" % (a.workers, fmt(shared + schedule(static))))
    print("%d workers, longest remaining chain first (needs the times): wall %s" % (a.workers, fmt(shared + schedule(longest))))


if __name__ == "__main__":
    main()
