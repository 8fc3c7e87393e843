#!/usr/bin/python3
"""Per-layer int8 error analysis of an MTRL model on chosen frames (docs/nn.md, Quantisation).

For each frame, `mtrl-infer --dump` is run on the float model and on the int8 model; then, per
tower and layer, the dequantised int8 tensor scale*(q - zp) is compared with the float one:
  err LSB    max |deq - float| in units of that tensor's scale
  sat        float values above the calibrated range (they clamp at 127), and max float / range max
and the output error is attributed to layers by propagation: starting from layer l's FLOAT
output quantised with layer l's own (scale, zp) -- i.e. every layer up to l made exact, up to
l's output rounding and clamping -- the int8 network (numpy, DESIGN §7 arithmetic) runs from
l+1 to the heads. "from l" is the output error left when everything before l+1 is exact, so
the step between two rows is what that layer adds. "from l, no clamp" drops the upper clamp of
layer l's quantised output: the step it removes is what saturation at layer l costs. Errors
are in % of each output's float range (--range-csv: an mtrl-compare --per-frame file of the
frames' float outputs; default: the range of the analysed frames).

usage: layer_error.py --infer MTRL_INFER --float F.mtrl --int8 Q.mtrl --data DIR
                      (--rows R1,R2,... | --per-frame CSV --worst K) [--range-csv CSV]
                      [--work DIR] [--json OUT]
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "train"))
import dataset as ds  # noqa: E402

LAYERS = ("conv1", "conv2", "conv3", "fc1", "fc2", "fc3")
OUTS = (("pos", ("x", "y", "z")), ("rot", ("qw", "qx", "qy", "qz")))


def srdhm(a, b):
    ab = a.astype(np.int64) * b.astype(np.int64)
    return (ab + (1 << 30)) >> 31  # a == b == INT32_MIN cannot happen with M > 0


def rdpot(x, e):
    mask = (np.int64(1) << e) - 1
    rem = x & mask
    thr = (mask >> 1) + (x < 0)
    return (x >> e) + (rem > thr)


def mbqm(acc, mult, shift):
    left = np.maximum(shift, 0)
    right = np.maximum(-shift, 0)
    x = acc.astype(np.int64) << left
    x = ((x + 2**31) % 2**32) - 2**31
    return rdpot(srdhm(x, mult), right)


class Dump:
    def __init__(self, d):
        self.d = d
        self.man = json.load(open(os.path.join(d, "manifest.json")))
        self.t = {e["name"]: e for e in self.man["tensors"]}

    def load(self, name):
        return np.load(os.path.join(self.d, self.t[name]["file"]))

    def requant(self, base):
        rq = self.t[base + ".requant"]
        return (np.load(os.path.join(self.d, rq["multiplier_file"])).astype(np.int64),
                np.load(os.path.join(self.d, rq["shift_file"])).astype(np.int64),
                rq["output_zero_point"], rq["act_min"], rq["act_max"])


def run_from(q, tower, start, x, clamp_top=True):
    """int8 network of `tower` from layer index `start` (0 = conv1) on int8-valued x (int64
    array, may exceed 127 when the caller did not clamp); returns the head outputs (float)."""
    zp_in = q.t["input"]["zero_point"] if start == 0 else q.t[tower + "." + LAYERS[start - 1] + ".out"]["zero_point"]
    for layer in LAYERS[start:] + ("head",):
        base = tower + "." + layer
        w = q.load(base + ".weight").astype(np.int64)
        b = q.load(base + ".bias").astype(np.int64)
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
            return acc.astype(np.float64) * q.load(base + ".output_scale").astype(np.float64)
        mult, shift, zp_out, lo, hi = q.requant(base)
        y = np.clip(mbqm(acc, mult, shift) + zp_out, lo, hi if clamp_top else None)
        if layer.startswith("conv"):
            ph, pw = y.shape[0] // 2, y.shape[1] // 2
            y = y[:ph * 2, :pw * 2].reshape(ph, 2, pw, 2, -1).max(axis=(1, 3))
        x = y
        zp_in = zp_out
    raise AssertionError("unreachable")


def quant(v, scale, zp, clamp_top=True):
    qv = np.round(v.astype(np.float64) / scale) + zp
    return np.clip(qv, -128, 127 if clamp_top else None).astype(np.int64)


def analyse(f, q, rng):
    res = {"layers": {}, "attribution": {}}
    for tower, names in OUTS:
        fout = np.array([f.man["outputs"][n] for n in names], dtype=np.float64)
        scale_out = np.array([rng[n] for n in names])
        pct = lambda v: (100.0 * (v - fout) / scale_out).tolist()  # noqa: E731
        res["attribution"][tower + ".int8"] = pct(np.array([q.man["outputs"][n] for n in names]))
        for i, layer in enumerate(LAYERS):
            base = tower + "." + layer
            e = q.t[base + ".out"]
            s, zp = e["scale"], e["zero_point"]
            top = s * (127 - zp)
            fl = f.load(base + ".out").astype(np.float64)
            deq = s * (q.load(base + ".out").astype(np.float64) - zp)
            res["layers"][base] = {
                "err_lsb_max": float(np.max(np.abs(deq - fl)) / s),
                "err_lsb_rms": float(np.sqrt(np.mean((deq - fl) ** 2)) / s),
                "sat_count": int(np.sum(fl > top + 0.5 * s)),
                "float_max_over_top": float(fl.max() / top),
            }
            res["attribution"][tower + ".from_" + layer] = pct(run_from(q, tower, i + 1, quant(fl, s, zp)))
            res["attribution"][tower + ".from_" + layer + "_noclamp"] = pct(
                run_from(q, tower, i + 1, quant(fl, s, zp, clamp_top=False)))
        res["attribution"][tower + ".no_clamp_anywhere"] = pct(
            run_from(q, tower, 0, q.load("input").astype(np.int64), clamp_top=False))
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--infer", required=True)
    ap.add_argument("--float", required=True)
    ap.add_argument("--int8", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--rows")
    ap.add_argument("--per-frame")
    ap.add_argument("--worst", type=int, default=3)
    ap.add_argument("--range-csv")
    ap.add_argument("--work")
    ap.add_argument("--json")
    a = ap.parse_args()
    names = [n for _, ns in OUTS for n in ns]
    rows = []
    if a.rows:
        rows = [int(r) for r in a.rows.split(",")]
    elif a.per_frame:
        pf = list(csv.DictReader(open(a.per_frame)))
        for n in names:
            for r in sorted(pf, key=lambda r: -float(r["err_pct_" + n]))[:a.worst]:
                if int(r["row"]) not in rows:
                    rows.append(int(r["row"]))
    else:
        ap.error("--rows or --per-frame is required")
    rng_src = a.range_csv or a.per_frame
    rng = {}
    if rng_src:
        pf = list(csv.DictReader(open(rng_src)))
        for n in names:
            v = [float(r["float_" + n]) for r in pf]
            rng[n] = max(v) - min(v)
    work = a.work or tempfile.mkdtemp(prefix="layer_error_")
    os.makedirs(work, exist_ok=True)
    data = ds.Dataset(a.data)
    results = {}
    fouts = {}
    for r in rows:
        ppm = os.path.join(work, "%06d.ppm" % r)
        ds.write_ppm(ppm, data.image(r))
        for kind, model in (("float", a.float), ("int8", a.int8)):
            subprocess.run([a.infer, "--model", model, "--image", ppm, "--dump", os.path.join(work, "%06d.%s" % (r, kind))],
                           check=True, stdout=subprocess.DEVNULL)
        fouts[r] = Dump(os.path.join(work, "%06d.float" % r))
    if not rng:
        for n in names:
            v = [fouts[r].man["outputs"][n] for r in rows]
            rng[n] = max(v) - min(v) or 1.0
    for r in rows:
        results[r] = analyse(fouts[r], Dump(os.path.join(work, "%06d.int8" % r)), rng)
        res = results[r]
        print("== frame %d" % r)
        print("  %-11s %8s %8s %6s %9s" % ("tensor", "maxLSB", "rmsLSB", "sat", "fmax/top"))
        for k, v in res["layers"].items():
            print("  %-11s %8.2f %8.3f %6d %9.3f" % (k, v["err_lsb_max"], v["err_lsb_rms"], v["sat_count"],
                                                     v["float_max_over_top"]))
        for tower, ns in OUTS:
            print("  output error %% of range, %s (%s)" % (tower, " ".join(ns)))
            for k, v in res["attribution"].items():
                if k.startswith(tower + "."):
                    print("    %-28s %s" % (k[len(tower) + 1:], " ".join("%+7.3f" % e for e in v)))
    if a.json:
        json.dump({str(k): v for k, v in results.items()}, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
