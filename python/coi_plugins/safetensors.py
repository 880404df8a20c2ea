"""A reader of `.safetensors` files into numpy arrays (the format: an 8-byte little-endian header
length, a JSON header of dtype, shape and byte range per tensor, then the raw bytes), so that a
plugin needs no package beyond numpy."""

import json
import struct

import numpy as np

_DTYPES = {"F16": np.float16, "F32": np.float32, "F64": np.float64, "U8": np.uint8,
           "I32": np.int32, "I64": np.int64}


def load(path):
    """Every tensor of the file at `path`, by name, as float32 for the float types."""
    with open(path, "rb") as f:
        data = f.read()
    (length,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + length])
    body = memoryview(data)[8 + length:]
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        begin, end = info["data_offsets"]
        array = np.frombuffer(body[begin:end], dtype=_DTYPES[info["dtype"]])
        array = array.reshape(info["shape"])
        tensors[name] = array.astype(np.float32) if array.dtype.kind == "f" else array.copy()
    return tensors
