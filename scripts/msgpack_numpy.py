"""msgpack with numpy arrays in openpi's convention (openpi_client/msgpack_numpy.py), the project's own copy.

    ndarray  {b"__ndarray__": True, b"data": arr.tobytes(), b"dtype": arr.dtype.str, b"shape": arr.shape}
    scalar   {b"__npgeneric__": True, b"data": x.item(), b"dtype": x.dtype.str}

The four keys are bytes (msgpack bin), as openpi writes them; unpacking accepts bytes or str keys. A client
written against openpi's module and one using this one produce the same bytes (tests/serve checks a golden).
Needs Debian's python3-msgpack and python3-numpy (/usr/bin/python3).
"""
import functools

import msgpack
import numpy as np


def pack_array(obj):
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {
            b"__ndarray__": True,
            b"data": obj.tobytes(),
            b"dtype": obj.dtype.str,
            b"shape": obj.shape,
        }
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _get(obj, key):
    if key.encode() in obj:
        return obj[key.encode()]
    return obj[key]


def unpack_array(obj):
    if b"__ndarray__" in obj or "__ndarray__" in obj:
        return np.ndarray(buffer=_get(obj, "data"), dtype=np.dtype(_get(obj, "dtype")), shape=_get(obj, "shape"))
    if b"__npgeneric__" in obj or "__npgeneric__" in obj:
        return np.dtype(_get(obj, "dtype")).type(_get(obj, "data"))
    return obj


Packer = functools.partial(msgpack.Packer, default=pack_array)
packb = functools.partial(msgpack.packb, default=pack_array)
Unpacker = functools.partial(msgpack.Unpacker, object_hook=unpack_array)
unpackb = functools.partial(msgpack.unpackb, object_hook=unpack_array)
