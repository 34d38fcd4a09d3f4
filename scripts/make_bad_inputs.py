#!/usr/bin/python3
"""Writes a corpus of malformed inputs — checkpoints, datasets, preset files — for tests/cli's bad-input sweep,
which runs every command that reads that kind of file on each one and expects a one-line error naming the file, a
non-zero exit and nothing written.

  /usr/bin/python3 scripts/make_bad_inputs.py OUT_DIR

OUT_DIR/checkpoints/*, OUT_DIR/datasets/*, OUT_DIR/configs/* (each kind also gets a FIFO and a folder), plus
OUT_DIR/valid.hdf5 (a good LIBERO-layout dataset, for commands that need one beside the bad file). Built from the
shipped checkpoint models/membench/full.safetensors and scripts/make_libero_fixture.py, so the bad files are
realistic: a real header cut short, a real weight in the wrong dtype, a real dataset with float images.
"""
import json
import os
import shutil
import struct
import subprocess
import sys

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(HERE, "analysis"))
import safetensors_np  # noqa: E402

CHECKPOINT = os.path.join(ROOT, "models", "membench", "full.safetensors")


def special_files(folder, name):
    """A FIFO nobody writes to and a folder, under names a user might pass."""
    os.mkfifo(os.path.join(folder, name + ".fifo"))
    os.makedirs(os.path.join(folder, name + ".folder"))


def checkpoints(out):
    raw = open(CHECKPOINT, "rb").read()
    open(os.path.join(out, "empty.safetensors"), "wb").close()
    open(os.path.join(out, "truncated_header.safetensors"), "wb").write(raw[:100])
    open(os.path.join(out, "truncated_data.safetensors"), "wb").write(raw[: len(raw) // 2])
    h = b"{not json"
    open(os.path.join(out, "garbage_header.safetensors"), "wb").write(struct.pack("<Q", len(h)) + h)
    tensors, meta = safetensors_np.load(CHECKPOINT)
    tensors = dict(tensors)
    # A weight of the right shape in another dtype.
    name = next(k for k in sorted(tensors) if k.startswith("model/") and tensors[k].dtype == np.float16)
    wrong = dict(tensors)
    wrong[name] = tensors[name].astype(np.int32)
    safetensors_np.save(os.path.join(out, "int_weight.safetensors"), wrong, meta)
    # The same weights, but the metadata says the autoencoder run wrote them.
    extra = json.loads(meta.get("extra", "{}"))
    extra["label"] = "autoencoder"
    safetensors_np.save(os.path.join(out, "autoencoder_phase.safetensors"), tensors, dict(meta, extra=json.dumps(extra)))
    # A valid safetensors file that is no memoryvam checkpoint (no metadata, other names).
    safetensors_np.save(os.path.join(out, "foreign.safetensors"), {"weight": np.zeros((4, 4), np.float32)})
    # A checkpoint with one weight missing.
    missing = {k: v for k, v in tensors.items() if k != name}
    safetensors_np.save(os.path.join(out, "missing_weight.safetensors"), missing, meta)
    special_files(out, "checkpoint")


def datasets(out, valid):
    open(os.path.join(out, "empty.hdf5"), "wb").close()
    open(os.path.join(out, "garbage.hdf5"), "wb").write(np.random.default_rng(0).bytes(4096))
    raw = open(valid, "rb").read()
    open(os.path.join(out, "truncated.hdf5"), "wb").write(raw[: len(raw) // 2])
    float_images = os.path.join(out, "float_images.hdf5")
    shutil.copy(valid, float_images)
    with h5py.File(float_images, "r+") as f:
        for demo in f["data"]:
            obs = f["data"][demo]["obs"]
            x = obs["agentview_rgb"][()] / 255.0
            del obs["agentview_rgb"]
            obs.create_dataset("agentview_rgb", data=x.astype(np.float32))
    no_demos = os.path.join(out, "no_demos.hdf5")
    with h5py.File(no_demos, "w") as f:
        f.create_group("data")
    missing_key = os.path.join(out, "missing_key.hdf5")
    subprocess.run([sys.executable, os.path.join(HERE, "make_libero_fixture.py"), missing_key, "--drop", "actions"],
                   check=True, stdout=subprocess.DEVNULL)
    special_files(out, "dataset")


def configs(out):
    with open(os.path.join(out, "syntax.toml"), "w") as f:
        f.write("[recap]\nnum_layers = [\n")
    with open(os.path.join(out, "typo.toml"), "w") as f:
        f.write(open(os.path.join(ROOT, "configs", "small.toml")).read().replace("num_layers = ", "num_layer = ", 1))
    with open(os.path.join(out, "wrong_type.toml"), "w") as f:
        f.write(open(os.path.join(ROOT, "configs", "small.toml")).read().replace("seed = 0", 'seed = "zero"', 1))
    with open(os.path.join(out, "unknown_section.toml"), "w") as f:
        f.write(open(os.path.join(ROOT, "configs", "small.toml")).read() + "\n[nonsense]\nvalue = 1\n")
    special_files(out, "preset")
    # A FIFO and a folder ending in .toml, since the loader takes *.toml as a path.
    os.mkfifo(os.path.join(out, "fifo.toml"))
    os.makedirs(os.path.join(out, "folder.toml"))


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: make_bad_inputs.py OUT_DIR")
    out = sys.argv[1]
    for sub in ("checkpoints", "datasets", "configs"):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    valid = os.path.join(out, "valid.hdf5")
    subprocess.run([sys.executable, os.path.join(HERE, "make_libero_fixture.py"), valid], check=True,
                   stdout=subprocess.DEVNULL)
    checkpoints(os.path.join(out, "checkpoints"))
    datasets(os.path.join(out, "datasets"), valid)
    configs(os.path.join(out, "configs"))


if __name__ == "__main__":
    main()
