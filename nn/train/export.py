#!/usr/bin/python3
"""Export a trained MTRL network to the project's float32 model file (docs/nn-format.md).

  /usr/bin/python3 nn/train/export.py --checkpoint RUN/checkpoint.pt --out float.mtrl

Also a small reader (read_model) used by the tests to check a file round-trips.
"""

import argparse
import os
import struct
import sys
import zlib

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

MAGIC = b"CNPYMTRL"
VERSION = 1
HEADER_BYTES = 64
ENTRY_BYTES = 80
DATA_ALIGN = 16
QUANT_ALIGN = 4
NAME_BYTES = 40
PRESET_NAME_BYTES = 16
KIND_FLOAT32 = 0
DTYPE_F32, DTYPE_I8, DTYPE_I32, DTYPE_NONE = 0, 1, 2, 3
HEADER_FMT = "<8sHHI16sBBHHHH3H3HHIf"
ENTRY_FMT = "<40sBBBB4IIIIII"
assert struct.calcsize(HEADER_FMT) == HEADER_BYTES and struct.calcsize(ENTRY_FMT) == ENTRY_BYTES


def _align(v, a):
    return (v + a - 1) // a * a


def encode_float_model(topo, tensors):
    """topo: model.Topology; tensors: [(name, float32 ndarray in file layout)]. Returns bytes."""
    conv = [l.out_channels for l in topo.towers[0][2] if l.kind == "conv_relu_pool"]
    dense = [l.out_channels for l in topo.towers[0][2] if l.kind == "dense_relu"]
    if len(conv) != 3 or len(dense) != 3:
        raise ValueError("topology has %d conv / %d dense layers per tower; the file header holds 3 + 3" % (len(conv), len(dense)))
    blobs = []
    for name, arr in tensors:
        a = np.ascontiguousarray(arr, dtype="<f4")
        if not np.all(np.isfinite(a)):
            raise ValueError("tensor %s holds NaN or Inf; refusing to export" % name)
        if len(name.encode()) >= NAME_BYTES:
            raise ValueError("tensor name %r longer than %d bytes" % (name, NAME_BYTES - 1))
        if not 1 <= a.ndim <= 4:
            raise ValueError("tensor %s has rank %d" % (name, a.ndim))
        blobs.append((name, a))
    n = len(blobs)
    at = HEADER_BYTES + ENTRY_BYTES * n
    offsets = []
    for _, a in blobs:
        at = _align(at, DATA_ALIGN)
        offsets.append(at)
        at += a.nbytes
    at = _align(at, QUANT_ALIGN)   # no quant records in a float model
    size = at + 4
    buf = bytearray(size)
    h, w, c = topo.input_shape
    struct.pack_into(HEADER_FMT, buf, 0, MAGIC, VERSION, HEADER_BYTES, size,
                     topo.preset.encode().ljust(PRESET_NAME_BYTES, b"\0"), topo.preset_id, KIND_FLOAT32, n,
                     h, w, c, *conv, *dense, ENTRY_BYTES, HEADER_BYTES, topo.input_mean)
    for i, ((name, a), off) in enumerate(zip(blobs, offsets)):
        shape = list(a.shape) + [0] * (4 - a.ndim)
        struct.pack_into(ENTRY_FMT, buf, HEADER_BYTES + ENTRY_BYTES * i, name.encode().ljust(NAME_BYTES, b"\0"),
                         DTYPE_F32, a.ndim, 0, 0, *shape, off, a.nbytes, 0, 0, 0)
        buf[off:off + a.nbytes] = a.tobytes()
    struct.pack_into("<I", buf, size - 4, zlib.crc32(bytes(buf[:size - 4])) & 0xFFFFFFFF)
    return bytes(buf)


def export_model(net, path):
    data = encode_float_model(net.topo, net.named_tensors())
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
    return len(data)


def read_model(path, with_quant=False):
    """Minimal reader: returns (header dict, {name: ndarray}), and with_quant also
    {name: (scales, zero points)} of every quantised tensor; raises ValueError on any problem."""
    with open(path, "rb") as f:
        buf = f.read()
    if len(buf) < HEADER_BYTES + 4:
        raise ValueError("%s: truncated (%d bytes)" % (path, len(buf)))
    (magic, version, hbytes, fbytes, preset, pid, kind, n, ih, iw, ic, c1, c2, c3, d1, d2, d3,
     ebytes, toff, mean) = struct.unpack_from(HEADER_FMT, buf, 0)
    if magic != MAGIC:
        raise ValueError("%s: bad magic %r" % (path, magic))
    if version != VERSION or hbytes != HEADER_BYTES or ebytes != ENTRY_BYTES:
        raise ValueError("%s: version %d / header %d / entry %d not supported" % (path, version, hbytes, ebytes))
    if fbytes != len(buf):
        raise ValueError("%s: file_bytes %d but file has %d" % (path, fbytes, len(buf)))
    crc = struct.unpack_from("<I", buf, len(buf) - 4)[0]
    if zlib.crc32(buf[:-4]) & 0xFFFFFFFF != crc:
        raise ValueError("%s: CRC mismatch" % path)
    header = dict(preset=preset.rstrip(b"\0").decode(), preset_id=pid, kind=kind, input_shape=(ih, iw, ic),
                  conv_channels=(c1, c2, c3), dense_widths=(d1, d2, d3), input_mean=mean)
    tensors = {}
    quant = {}
    np_types = {DTYPE_F32: "<f4", DTYPE_I8: "i1", DTYPE_I32: "<i4"}
    for i in range(n):
        e = struct.unpack_from(ENTRY_FMT, buf, toff + ENTRY_BYTES * i)
        name = e[0].rstrip(b"\0").decode()
        dtype, rank = e[1], e[2]
        shape = tuple(e[5:5 + rank])
        off, nbytes, qoff, qcount = e[9], e[10], e[11], e[12]
        if qcount:
            if qoff + 8 * qcount > len(buf) - 4:
                raise ValueError("%s: %s quant records outside the file" % (path, name))
            quant[name] = (np.frombuffer(buf, dtype="<f4", count=qcount, offset=qoff),
                           np.frombuffer(buf, dtype="<i4", count=qcount, offset=qoff + 4 * qcount))
        if dtype == DTYPE_NONE:
            tensors[name] = None
            continue
        tensors[name] = np.frombuffer(buf, dtype=np_types[dtype], count=nbytes // np.dtype(np_types[dtype]).itemsize,
                                      offset=off).reshape(shape)
    return (header, tensors, quant) if with_quant else (header, tensors)


def main():
    import torch
    import model as mdl
    ap = argparse.ArgumentParser(description="Export an MTRL checkpoint to a float32 model file.")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if not os.path.isfile(a.checkpoint):
        print("error: no checkpoint at %s" % a.checkpoint, file=sys.stderr)
        return 1
    ck = torch.load(a.checkpoint)
    topo = mdl.Topology.from_dict(ck["topology"])
    net = mdl.build(ck.get("arch", "mtrl"), topo)
    net.load_state_dict(ck["model"])
    try:
        size = export_model(net, a.out)
    except ValueError as e:
        print("error: %s" % e, file=sys.stderr)
        return 1
    print("wrote %s: %s, preset %s, %d bytes (epoch %d, step %d)" % (a.out, ck.get("arch", "mtrl"), topo.preset, size, ck["epoch"], ck["step"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
