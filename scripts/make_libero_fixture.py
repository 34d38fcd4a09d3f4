#!/usr/bin/python3
"""Writes a tiny HDF5 file in the real LIBERO / LIBERO-Mem layout with h5py, for the data reader's tests.

Run with Debian's interpreter (it has h5py):  /usr/bin/python3 scripts/make_libero_fixture.py OUT.hdf5

The layout follows LIBERO's scripts/create_dataset.py: float64 low-dim arrays, uint8 rewards/dones, extra keys
(states, robot_states, obs/ee_states) that memoryvam ignores, the instruction only inside the data group's
problem_info JSON, and no memoryvam attributes. Values are closed-form so the C++ test can recompute them:
  actions[t, j]            = 0.01 * t + 0.1 * j - 0.3 + 1000 * d     (d = demo number)
  obs/agentview_rgb[t,y,x,c]   = (7 t + 3 y + 5 x + c + d) % 256
  obs/eye_in_hand_rgb[t,y,x,c] = (255 - (7 t + 3 y + 5 x + c + d)) % 256
  obs/ee_pos[t, k] = t + 0.5 k;  obs/ee_ori[t, k] = -t - 0.25 k;  obs/gripper_states[t, k] = 0.04 * (k + 1)
  obs/joint_states[t, k] = 0.1 * k + t;  rewards = dones = 0 except 1 on the last step
Demos are demo_0, demo_1 and demo_10 with T = 3, 4, 5 (so ordering must be numeric).
Options: --drop KEY removes data/demo_1/KEY (e.g. obs/ee_pos) to make a missing-key file;
--no-problem-info leaves the instruction out entirely.
"""
import argparse
import json

import h5py
import numpy as np

H, W = 6, 8
INSTRUCTION = "pick up the black bowl and place it back on the plate"


def demo_arrays(d, T):
    t = np.arange(T)[:, None]
    actions = 0.01 * t + 0.1 * np.arange(7)[None, :] - 0.3 + 1000.0 * d
    tt, yy, xx, cc = np.meshgrid(np.arange(T), np.arange(H), np.arange(W), np.arange(3), indexing="ij")
    base = 7 * tt + 3 * yy + 5 * xx + cc + d
    agent = (base % 256).astype(np.uint8)
    eye = ((255 - base) % 256).astype(np.uint8)
    k3 = np.arange(3)[None, :]
    ee_pos = t + 0.5 * k3
    ee_ori = -t - 0.25 * k3
    gripper = np.tile(np.array([[0.04, 0.08]]), (T, 1))
    joints = 0.1 * np.arange(7)[None, :] + t
    last = np.zeros(T, dtype=np.uint8)
    last[-1] = 1
    return dict(actions=actions.astype(np.float64), agent=agent, eye=eye, ee_pos=ee_pos.astype(np.float64),
                ee_ori=ee_ori.astype(np.float64), gripper=gripper.astype(np.float64),
                joints=joints.astype(np.float64), rewards=last.copy(), dones=last.copy())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--drop", default="")
    ap.add_argument("--no-problem-info", action="store_true")
    args = ap.parse_args()

    with h5py.File(args.out, "w") as f:
        grp = f.create_group("data")
        # LIBERO's data-group attributes.
        grp.attrs["env_name"] = "Libero_Tabletop_Manipulation"
        if not args.no_problem_info:
            grp.attrs["problem_info"] = json.dumps({"problem_name": "libero_tabletop_manipulation",
                                                    "domain_name": "robosuite",
                                                    "language_instruction": INSTRUCTION})
        grp.attrs["bddl_file_name"] = "libero/bddl_files/libero_mem/bowl_to_plate.bddl"
        grp.attrs["bddl_file_content"] = "(define (problem LIBERO_Tabletop_Manipulation) ...)"
        grp.attrs["env_args"] = json.dumps({"type": 1, "env_name": "Libero_Tabletop_Manipulation",
                                            "env_kwargs": {"camera_heights": H, "camera_widths": W}})
        grp.attrs["macros_image_convention"] = "opengl"
        total = 0
        for d, T in ((0, 3), (1, 4), (10, 5)):
            a = demo_arrays(d, T)
            ep = grp.create_group(f"demo_{d}")
            ep.attrs["num_samples"] = T
            ep.attrs["model_file"] = "<mujoco model=\"base\"/>"
            ep.attrs["init_state"] = np.zeros(79)
            ep.create_dataset("actions", data=a["actions"])
            ep.create_dataset("states", data=np.zeros((T, 79)))
            ep.create_dataset("robot_states", data=np.zeros((T, 9)))
            ep.create_dataset("rewards", data=a["rewards"])
            ep.create_dataset("dones", data=a["dones"])
            obs = ep.create_group("obs")
            obs.create_dataset("agentview_rgb", data=a["agent"], compression="gzip")
            obs.create_dataset("eye_in_hand_rgb", data=a["eye"])
            obs.create_dataset("ee_pos", data=a["ee_pos"])
            obs.create_dataset("ee_ori", data=a["ee_ori"])
            obs.create_dataset("ee_states", data=np.concatenate([a["ee_pos"], a["ee_ori"]], axis=1))
            obs.create_dataset("gripper_states", data=a["gripper"])
            obs.create_dataset("joint_states", data=a["joints"])
            total += T
        grp.attrs["num_demos"] = 3
        grp.attrs["total"] = total
        if args.drop:
            del grp["demo_1/" + args.drop]


if __name__ == "__main__":
    main()
