#!/usr/bin/env python3
"""Golden frames for the serve wire codec (tests/serve_wire/wire_test.cpp), packed with scripts/msgpack_numpy.py.

Contents are closed-form, so the C++ test checks values without a second copy of the data:
  observation.msgpack  image[h, w, c] = (7h + 3w + c) % 256, [64, 64, 3] uint8;
                       state = [0.5 - 0.125 i for i in 0..7] float64 (openpi's LIBERO client sends float64);
                       history_image [2, 64, 64, 3]: frame k = (image + 50 (k + 1)) % 256;
                       wrist_image [32, 32, 3] zeros; prompt; infer False; a numpy bool scalar for reset = False.
Run: /usr/bin/python3 scripts/golden/serve_wire_golden.py tests/data/golden/serve
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import msgpack_numpy  # noqa: E402

PROMPT = "pick up the bowl and place it back on the plate"


def image():
    h, w, c = np.meshgrid(np.arange(64), np.arange(64), np.arange(3), indexing="ij")
    return ((7 * h + 3 * w + c) % 256).astype(np.uint8)


def main(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    img = image()
    history = np.stack([((img.astype(np.int64) + 50 * (k + 1)) % 256).astype(np.uint8) for k in range(2)])
    obs = {
        "observation/image": img,
        "observation/wrist_image": np.zeros((32, 32, 3), np.uint8),
        "observation/state": np.array([0.5 - 0.125 * i for i in range(8)], np.float64),
        "observation/history_image": history,
        "prompt": PROMPT,
        "infer": False,
        "reset": np.bool_(False),
    }
    with open(os.path.join(out_dir, "observation.msgpack"), "wb") as f:
        f.write(msgpack_numpy.packb(obs))
    print(f"wrote {out_dir}/observation.msgpack")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/data/golden/serve")
