#!/usr/bin/python3
"""Independent numpy re-implementation of the int8 network (DESIGN §7) checked against an
`mtrl-infer --dump DIR` of an int8 model: every layer's int8 tensor, the head accumulators and
the seven outputs must match exactly. Usage: check_dump.py DIR"""
import json
import sys

import numpy as np


def srdhm(a, b):
    a = a.astype(np.int64)
    ab = a * np.int64(b) if np.isscalar(b) else a * b.astype(np.int64)
    out = (ab + (1 << 30)) >> 31
    sat = (a == -2**31) & (np.asarray(b) == -2**31)
    return np.where(sat, 2**31 - 1, out)


def rdpot(x, e):
    x = x.astype(np.int64)
    e = np.asarray(e, dtype=np.int64)
    mask = (np.int64(1) << e) - 1
    rem = x & mask
    thr = (mask >> 1) + (x < 0)
    return (x >> e) + (rem > thr)


def mbqm(acc, mult, shift):
    left = np.maximum(shift, 0)
    right = np.maximum(-shift, 0)
    x = (acc.astype(np.int64) << left)
    x = ((x + 2**31) % 2**32) - 2**31  # int32 wrap like x * (1 << left)
    return rdpot(srdhm(x, mult), right)


def main(d):
    man = json.load(open(d + "/manifest.json"))
    t = {e["name"]: e for e in man["tensors"]}
    load = lambda n: np.load(d + "/" + t[n]["file"])
    x_in = load("input").astype(np.int64)
    outputs = []
    checked = 0
    for tower in ("pos", "rot"):
        x = x_in
        zp_in = t["input"]["zero_point"]
        for layer in ("conv1", "conv2", "conv3", "fc1", "fc2", "fc3", "head"):
            base = tower + "." + layer
            w = load(base + ".weight").astype(np.int64)
            b = load(base + ".bias").astype(np.int64)
            if layer.startswith("conv"):
                H, W, C = x.shape
                oh, ow = H - 2, W - 2
                cols = np.zeros((oh, ow, 3, 3, C), dtype=np.int64)
                for ky in range(3):
                    for kx in range(3):
                        cols[:, :, ky, kx, :] = x[ky:ky + oh, kx:kx + ow, :]
                acc = np.tensordot(cols - zp_in, w, axes=([2, 3, 4], [1, 2, 3])) + b
            else:
                acc = (x.reshape(-1) - zp_in) @ w.T + b
            if layer == "head":
                acc_dump = load(base + ".acc").astype(np.int64)
                assert np.array_equal(acc, acc_dump), base + ": head accumulators differ"
                scale = load(base + ".output_scale")
                outputs += list((acc.astype(np.float32) * scale).astype(np.float32))
                checked += 1
                break
            rq = t[base + ".requant"]
            mult = np.load(d + "/" + rq["multiplier_file"]).astype(np.int64)
            shift = np.load(d + "/" + rq["shift_file"]).astype(np.int64)
            y = mbqm(acc, mult, shift) + rq["output_zero_point"]
            y = np.clip(y, rq["act_min"], rq["act_max"])
            if layer.startswith("conv"):
                conv = load(base + ".conv").astype(np.int64)
                assert np.array_equal(y, conv), base + ": conv output differs"
                ph, pw = y.shape[0] // 2, y.shape[1] // 2
                y = y[:ph * 2, :pw * 2].reshape(ph, 2, pw, 2, -1).max(axis=(1, 3))
                checked += 1
            out = load(base + ".out").astype(np.int64)
            assert np.array_equal(y, out), base + ": output differs"
            sat = np.mean((out == 127) | (out == rq["act_min"]))
            print("%-10s ok  range [%4d, %4d]  at clamp %.0f%%" % (base, out.min(), out.max(), 100 * sat))
            checked += 1
            x = y
            zp_in = rq["output_zero_point"]
    names = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    for n, v in zip(names, outputs):
        want = man["outputs"][n]
        assert abs(v - want) <= 1e-6 * max(1.0, abs(want)), "output %s: %r vs %r" % (n, v, want)
    print("check_dump: %d tensors and 7 outputs match" % checked)


if __name__ == "__main__":
    main(sys.argv[1])
