#!/usr/bin/python3
"""Checks, with h5py, that a dataset written by memoryvam has the LIBERO / LIBERO-Mem keys, shapes and dtypes.

Run with Debian's interpreter:  /usr/bin/python3 scripts/check_dataset.py FILE.hdf5 [--demos N] [--resolution R]

Exits 1 with one line per problem; on success prints one JSON line summarising the file (per-demo length and
sums of actions and agent-view pixels) so a caller can compare the numbers with what it wrote.
"""
import argparse
import json
import sys

import h5py
import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("path")
    ap.add_argument("--demos", type=int, default=-1, help="expected number of demos (-1: any)")
    ap.add_argument("--resolution", type=int, default=-1, help="expected image height and width (-1: any)")
    args = ap.parse_args()
    problems = []
    summary = {"demos": []}

    def need(cond, msg):
        if not cond:
            problems.append(msg)
        return cond

    with h5py.File(args.path, "r") as f:
        if not need("data" in f, "missing group data"):
            print("\n".join(problems))
            return 1
        data = f["data"]
        demos = sorted((k for k in data.keys() if k.startswith("demo_")), key=lambda k: int(k[5:]))
        if args.demos >= 0:
            need(len(demos) == args.demos, f"expected {args.demos} demos, found {len(demos)}")
        # LIBERO's data-group attributes.
        for key in ("total", "env_args", "problem_info"):
            need(key in data.attrs, f"data.attrs missing {key}")
        info = json.loads(data.attrs.get("problem_info", "{}"))
        need(isinstance(info.get("language_instruction"), str), "problem_info has no language_instruction")
        json.loads(data.attrs.get("env_args", "{}"))
        total = 0
        for name in demos:
            g = data[name]
            T = g["actions"].shape[0] if "actions" in g else -1
            total += max(T, 0)
            expect = {
                "actions": ((T, 7), "f"),
                "rewards": ((T,), "f"),
                "dones": ((T,), "u"),
                "subgoal_progress": ((T,), "i"),
                "obs/ee_pos": ((T, 3), "f"),
                "obs/ee_ori": ((T, 3), "f"),
                "obs/gripper_states": ((T, 2), "f"),
            }
            for key, (shape, kind) in expect.items():
                if need(key in g, f"{name}: missing {key}"):
                    ds = g[key]
                    need(ds.shape == shape, f"{name}/{key}: shape {ds.shape}, expected {shape}")
                    need(ds.dtype.kind == kind, f"{name}/{key}: dtype {ds.dtype}, expected kind {kind}")
            if need("obs/joint_states" in g, f"{name}: missing obs/joint_states"):
                js = g["obs/joint_states"]
                need(js.ndim == 2 and js.shape[0] == T, f"{name}/obs/joint_states: shape {js.shape}")
            for cam in ("agentview_rgb", "eye_in_hand_rgb"):
                key = "obs/" + cam
                if need(key in g, f"{name}: missing {key}"):
                    ds = g[key]
                    need(ds.dtype == np.uint8, f"{name}/{key}: dtype {ds.dtype}, expected uint8")
                    need(ds.ndim == 4 and ds.shape[0] == T and ds.shape[3] == 3,
                         f"{name}/{key}: shape {ds.shape}, expected (T, H, W, 3)")
                    if args.resolution > 0:
                        need(ds.shape[1:3] == (args.resolution, args.resolution),
                             f"{name}/{key}: image size {ds.shape[1:3]}, expected {args.resolution}")
            if "dones" in g and T > 0:
                need(int(g["dones"][-1]) == 1, f"{name}: last done is not 1")
            need(int(g.attrs.get("num_samples", -1)) == T, f"{name}: attrs num_samples != {T}")
            for key in ("task", "instruction", "seed", "success"):
                need(key in g.attrs, f"{name}: attrs missing {key}")
            if not problems:
                summary["demos"].append({
                    "name": name, "T": T,
                    "task": str(g.attrs["task"]),
                    "seed": int(g.attrs["seed"]),
                    "action_sum": float(np.asarray(g["actions"], dtype=np.float64).sum()),
                    "agentview_sum": int(np.asarray(g["obs/agentview_rgb"], dtype=np.int64).sum()),
                    "progress_last": int(g["subgoal_progress"][-1]),
                })
        need(int(data.attrs.get("total", -1)) == total, f"data.attrs total != {total}")
    if problems:
        print("\n".join(problems))
        return 1
    summary["num_demos"] = len(demos)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
