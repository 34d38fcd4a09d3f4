#!/usr/bin/python3
"""Plain-numpy safetensors reader/writer used by the test suite to check that memoryvam's files are standard.

  safetensors_interop.py write OUT   writes every dtype with known values (memoryvam must read them)
  safetensors_interop.py check IN    reads a file memoryvam wrote with the same values; exit 1 on any mismatch

Values: element i (row-major, shape (2, 3)) is (i - 2.5) * 0.5 for floats, 3 * i - 7 for signed ints,
(37 * i) % 256 for U8 and i % 2 == 0 for BOOL. BF16 is written as the upper 16 bits of float32.
"""
import json
import struct
import sys

import numpy as np

SHAPE = (2, 3)
N = 6
NUMPY = {"F64": np.float64, "F32": np.float32, "F16": np.float16, "I64": np.int64, "I32": np.int32,
         "I16": np.int16, "I8": np.int8, "U8": np.uint8, "BOOL": np.bool_}


def expected(dtype):
    i = np.arange(N, dtype=np.float64)
    if dtype in ("F64", "F32", "F16", "BF16"):
        v = (i - 2.5) * 0.5
    elif dtype == "U8":
        v = (37 * i) % 256
    elif dtype == "BOOL":
        v = (i % 2) == 0
    else:
        v = 3 * i - 7
    return v.reshape(SHAPE)


def encode(dtype, values):
    if dtype == "BF16":
        bits = values.astype("<f4").view("<u4") >> 16
        return bits.astype("<u2").tobytes()
    return values.astype(np.dtype(NUMPY[dtype]).newbyteorder("<")).tobytes()


def decode(dtype, raw, shape):
    if dtype == "BF16":
        bits = np.frombuffer(raw, dtype="<u2").astype("<u4") << 16
        return bits.view("<f4").astype(np.float64).reshape(shape)
    return np.frombuffer(raw, dtype=np.dtype(NUMPY[dtype]).newbyteorder("<")).reshape(shape)


def write(path):
    header, blobs, offset = {"__metadata__": {"writer": "python"}}, [], 0
    for dtype in ["F64", "F32", "F16", "BF16", "I64", "I32", "I16", "I8", "U8", "BOOL"]:
        b = encode(dtype, expected(dtype))
        header["t_" + dtype] = {"dtype": dtype, "shape": list(SHAPE), "data_offsets": [offset, offset + len(b)]}
        offset += len(b)
        blobs.append(b)
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def check(path):
    data = open(path, "rb").read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n])
    body = data[8 + n:]
    if header.get("__metadata__", {}).get("writer") != "memoryvam":
        print("metadata writer != memoryvam:", header.get("__metadata__"))
        return 1
    names = [k for k in header if k != "__metadata__"]
    if len(names) != 10:
        print("expected 10 tensors, got", names)
        return 1
    for name in names:
        e = header[name]
        got = decode(e["dtype"], body[e["data_offsets"][0]:e["data_offsets"][1]], tuple(e["shape"]))
        want = expected(e["dtype"])
        if got.shape != want.shape or not np.array_equal(got.astype(np.float64), want.astype(np.float64)):
            print("mismatch in", name, got, want)
            return 1
    print("ok: %d tensors" % len(names))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("write", "check"):
        print(__doc__)
        sys.exit(2)
    sys.exit(write(sys.argv[2]) or 0 if sys.argv[1] == "write" else check(sys.argv[2]))
