#!/usr/bin/python3
"""Blend two int8 models of one lineage into a float model (weight-space interpolation).

  /usr/bin/python3 nn/train/blend.py --a A_int8.mtrl --b B_int8.mtrl --alpha 0.5 --out float.mtrl
  /usr/bin/python3 nn/train/blend.py --a A_int8.mtrl --out float.mtrl      # dequantise A only
  ... --checkpoint RUN.pt [--labels heading|world]   # also a train.py checkpoint, for --init

Interpolating the weights of a model and of its fine-tuned descendant (Wortsman et al. 2022,
"Robust fine-tuning of zero-shot models", WiSE-FT) keeps much of what each does well. Only the
int8 files of earlier rounds survive, so this works from them:

1. Dequantise (docs/nn-format.md): weight = s_w[c] * q, bias = s_in * s_w[c] * q_b, where s_in
   is the scale of the layer's input tensor (`input` for conv1, else the previous layer's
   `out`). The result computes the int8 network's function up to activation rounding.
2. Canonicalise: mtrl-quantize's cross-layer equalisation rescales each hidden channel by a
   positive factor (moved into the next layer), differently in each file, so two files' weights
   do not line up channel by channel even when their float models did. ReLU and max-pool commute
   with positive scales, so each hidden channel of conv1..fc3 is divided by the norm of its row
   (weights and bias together) and the next layer's input column(s) multiplied by it: the
   function is unchanged and both files end in the same parametrisation.
3. Interpolate: (1 - alpha) * A + alpha * B, tensor by tensor, then write a float32 model file
   for mtrl-quantize. Both files must be the same preset (the reader's checks) and int8.

With --checkpoint the result is also written as a train.py checkpoint (weights, topology, arch
mtrl, the label frame given by --labels, default heading as the forest models), so a new round
can be trained from it with `train.py --init RUN.pt` (fresh optimiser, epoch 0).

The two models must share their training lineage (B fine-tuned from A, as round 6 from round 5):
two independently trained networks have permuted hidden units and do not interpolate.
"""

import argparse
import os
import struct
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import export  # noqa: E402
import model as mdl  # noqa: E402

KIND_INT8 = 1


class BlendError(Exception):
    pass


def read_int8(path):
    """(topology, {name: float64 ndarray in file layout}) of an int8 model file, dequantised."""
    try:
        header, tensors, quant = export.read_model(path, with_quant=True)
    except ValueError as e:                 # the reader's message names the file
        raise BlendError(str(e))
    except (OSError, struct.error) as e:
        raise BlendError("%s: %s" % (path, e))
    if header["kind"] != KIND_INT8:
        raise BlendError("%s: model kind %d, not int8 (1): blend.py reads quantised files" % (path, header["kind"]))
    topo = mdl.load_topology(header["preset"])
    if tuple(header["input_shape"]) != tuple(topo.input_shape):
        raise BlendError("%s: input %s, preset %s has %s" % (path, header["input_shape"], topo.preset,
                                                            topo.input_shape))
    out = {}
    for prefix, _, layers in topo.towers:
        s_in = quant.get("input")
        for l in layers:
            base = "%s.%s" % (prefix, l.name)
            for role in ("weight", "bias"):
                if tensors.get(base + "." + role) is None:
                    raise BlendError("%s: tensor %s.%s missing" % (path, base, role))
            if s_in is None or base + ".weight" not in quant:
                raise BlendError("%s: quantisation of %s or its input missing" % (path, base))
            s_w = quant[base + ".weight"][0].astype(np.float64)
            w = tensors[base + ".weight"].astype(np.float64)
            b = tensors[base + ".bias"].astype(np.float64)
            if tuple(w.shape) != tuple(l.weight_shape):
                raise BlendError("%s: %s shape %s, preset wants %s" % (path, base, w.shape, l.weight_shape))
            bshape = (-1,) + (1,) * (w.ndim - 1)
            out[base + ".weight"] = w * s_w.reshape(bshape)
            out[base + ".bias"] = b * s_w * float(s_in[0][0])
            if l.kind != "head":
                if base + ".out" not in quant:
                    raise BlendError("%s: %s.out quantisation missing" % (path, base))
                s_in = quant[base + ".out"]
    return topo, out


def canonicalise(topo, t):
    """Moves each hidden channel's row norm into the next layer (function unchanged)."""
    t = {k: v.copy() for k, v in t.items()}
    for prefix, _, layers in topo.towers:
        for l, nxt in zip(layers[:-1], layers[1:]):
            w, b = t["%s.%s.weight" % (prefix, l.name)], t["%s.%s.bias" % (prefix, l.name)]
            rows = w.reshape(w.shape[0], -1)
            s = np.sqrt(np.sum(rows * rows, axis=1) + b * b)
            s[s == 0.0] = 1.0                                   # a dead channel stays as it is
            w /= s.reshape((-1,) + (1,) * (w.ndim - 1))
            b /= s
            wn = t["%s.%s.weight" % (prefix, nxt.name)]
            if nxt.kind == "conv_relu_pool":                    # OHWI: input channel is the last axis
                wn *= s
            elif l.kind == "conv_relu_pool":                    # fc1 after conv3: HWC-flattened input
                c = s.shape[0]
                wn.reshape(wn.shape[0], -1, c)[...] *= s
            else:
                wn *= s.reshape(1, -1)
    return t


def write_checkpoint(topo, t, path, label_frame):
    """A train.py checkpoint of the float tensors t (file layout) for --init."""
    import torch
    net = mdl.build("mtrl", topo)
    with torch.no_grad():
        for (prefix, _, layers), tower in zip(topo.towers, net.towers):
            convs, denses = iter(tower.convs), iter(tower.denses)
            for l in layers:
                w = t["%s.%s.weight" % (prefix, l.name)]
                if l.kind == "conv_relu_pool":
                    m, w = next(convs), w.transpose(0, 3, 1, 2)     # OHWI -> OIHW
                else:
                    m = next(denses)
                m.weight.copy_(torch.as_tensor(np.ascontiguousarray(w), dtype=torch.float32))
                m.bias.copy_(torch.as_tensor(t["%s.%s.bias" % (prefix, l.name)], dtype=torch.float32))
    tmp = path + ".tmp"
    torch.save(dict(model=net.state_dict(), topology=topo.as_dict(), arch="mtrl", label_frame=label_frame,
                    epoch=0, step=0, source="blend.py"), tmp)
    os.replace(tmp, path)


def float_model_bytes(topo, t):
    """The float32 model file (export.encode_float_model) of tensors t, in the file's order."""
    names = ["%s.%s.%s" % (prefix, l.name, role) for prefix, _, layers in topo.towers for l in layers
             for role in ("weight", "bias")]
    return export.encode_float_model(topo, [(n, t[n].astype(np.float32)) for n in names])


def blend(a, b, alpha):
    return {k: (1.0 - alpha) * a[k] + alpha * b[k] for k in a}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--a", required=True, help="int8 model file (alpha 0)")
    ap.add_argument("--b", help="int8 model file (alpha 1); without it, A is dequantised alone")
    ap.add_argument("--alpha", type=float, default=0.5, help="weight of B, 0..1 (default 0.5)")
    ap.add_argument("--out", required=True, help="float32 model file to write")
    ap.add_argument("--checkpoint", help="also write the result as a train.py checkpoint (for train.py --init)")
    ap.add_argument("--labels", default="heading", choices=("heading", "world"),
                    help="label frame recorded in --checkpoint (default heading: the forest models')")
    a = ap.parse_args(argv)
    if not (0.0 <= a.alpha <= 1.0):
        ap.error("--alpha %r is outside 0..1" % a.alpha)
    try:
        topo, ta = read_int8(a.a)
        ta = canonicalise(topo, ta)
        if a.b:
            topo_b, tb = read_int8(a.b)
            if topo_b.preset != topo.preset:
                raise BlendError("%s is preset %s, %s is %s" % (a.a, topo.preset, a.b, topo_b.preset))
            ta = blend(ta, canonicalise(topo_b, tb), a.alpha)
        data = float_model_bytes(topo, ta)
    except (BlendError, ValueError) as e:
        print("error: %s" % e, file=sys.stderr)
        return 2
    tmp = a.out + ".tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, a.out)
    print("wrote %s: float32, preset %s, %d bytes (%s)" % (
        a.out, topo.preset, len(data), "alpha %g of %s" % (a.alpha, a.b) if a.b else "dequantised"))
    if a.checkpoint:
        write_checkpoint(topo, ta, a.checkpoint, a.labels)
        print("wrote %s: train.py checkpoint (mtrl, %s labels) for --init" % (a.checkpoint, a.labels))
    return 0


if __name__ == "__main__":
    sys.exit(main())
