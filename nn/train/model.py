#!/usr/bin/python3
"""The MTRL network in PyTorch, built from the project's single topology description.

The topology lives in nn/model/model.hpp (presets + layer rules). This module never restates
it: it reads the layer table the C++ code derives -- `mtrl-describe --json`, committed as
nn/model/presets.json (kept up to date by tests/nn) -- or, as a last resort, the preset table
parsed out of nn/model/model.hpp itself, expanded with the same rules (conv3x3 valid + ReLU +
maxpool2 floor, HWC flatten). tests/nn_train checks that all routes agree.

Tensor layouts match the model file (docs/nn-format.md): conv weights OHWI, dense {out, in},
flatten in HWC order, input = BGR pixels (0..255) minus one scalar mean.
"""

import json
import os
import re
import shutil
import subprocess

import torch
import torch.nn as nn

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MODEL_HPP = os.path.join(REPO_ROOT, "nn", "model", "model.hpp")
PRESETS_JSON = os.path.join(REPO_ROOT, "nn", "model", "presets.json")

# Paper's loss (DESIGN §6): per output w*|error|, w = 0.1 except qx 0.05.
LOSS_WEIGHT = 0.1
LOSS_WEIGHT_QX = 0.05
ROT_DROPOUT = 0.2      # after the rotation tower's first dense layer (published code)
LEARNING_RATE = 1e-4   # Adam, default betas
HEAD_INIT_SCALE = 0.05  # head weights at start, relative to PyTorch's default init


class TopologyError(Exception):
    pass


class Layer:
    def __init__(self, name, kind, in_shape, conv_out, out, out_channels, weight_shape):
        self.name, self.kind = name, kind
        self.in_shape, self.conv_out, self.out = tuple(in_shape), tuple(conv_out), tuple(out)
        self.out_channels = int(out_channels)
        self.weight_shape = tuple(int(v) for v in weight_shape)

    def as_dict(self):
        return dict(name=self.name, kind=self.kind, in_shape=self.in_shape, conv_out=self.conv_out,
                    out=self.out, out_channels=self.out_channels, weight_shape=self.weight_shape)


class Topology:
    """One preset's layer table: towers[t] = (prefix, output names, [Layer...])."""

    def __init__(self, preset, preset_id, input_shape, input_mean, towers, source):
        self.preset, self.preset_id = preset, int(preset_id)
        self.input_shape = tuple(int(v) for v in input_shape)  # (H, W, C)
        self.input_mean = float(input_mean)
        self.towers = towers
        self.source = source

    @property
    def output_names(self):
        return [n for _, names, _ in self.towers for n in names]

    def parameters(self):
        n = 0
        for _, _, layers in self.towers:
            for l in layers:
                w = 1
                for v in l.weight_shape:
                    w *= v
                n += w + l.out_channels
        return n

    def as_dict(self):
        return dict(preset=self.preset, preset_id=self.preset_id, input_shape=self.input_shape,
                    input_mean=self.input_mean, source=self.source,
                    towers=[dict(prefix=p, outputs=list(o), layers=[l.as_dict() for l in ls])
                            for p, o, ls in self.towers])

    @staticmethod
    def from_dict(d):
        towers = [(t["prefix"], list(t["outputs"]),
                   [Layer(**l) for l in t["layers"]]) for t in d["towers"]]
        return Topology(d["preset"], d["preset_id"], d["input_shape"], d["input_mean"], towers,
                        d.get("source", "checkpoint"))


# --------------------------------------------------------------------------------------------
# Route 1: mtrl-describe --json (the C++ layer table)


def find_describe_tool():
    """mtrl-describe from $MTRL_DESCRIBE, PATH, or a build folder of this checkout."""
    env = os.environ.get("MTRL_DESCRIBE")
    if env:
        return env
    found = shutil.which("mtrl-describe")
    if found:
        return found
    build = os.path.join(REPO_ROOT, "build")
    if os.path.isdir(build):
        cands = []
        for sub in sorted(os.listdir(build)):
            p = os.path.join(build, sub, "nn", "tools", "mtrl-describe")
            if os.path.isfile(p) and os.access(p, os.X_OK):
                cands.append((os.path.getmtime(p), p))
        if cands:
            return max(cands)[1]
    return None


def _shape3(v):
    if isinstance(v, dict):
        return (int(v["h"]), int(v["w"]), int(v["c"]))
    return tuple(int(x) for x in v)


def topology_from_describe_json(doc, preset):
    """Accepts the JSON printed by `mtrl-describe --json` (one preset or {"presets": [...]})."""
    presets = doc.get("presets", [doc]) if isinstance(doc, dict) else doc
    for p in presets:
        if p.get("name", p.get("preset")) != preset:
            continue
        towers = []
        for t in p["towers"]:
            layers = []
            for l in t["layers"]:
                layers.append(Layer(l["name"], l["kind"], _shape3(l["in"]), _shape3(l["conv_out"]),
                                    _shape3(l["out"]), l["out_channels"], l["weight_shape"]))
            towers.append((t.get("prefix", t.get("name")), list(t["outputs"]), layers))
        inp = p["input"]
        shape = _shape3(inp["shape"] if isinstance(inp, dict) and "shape" in inp else inp)
        mean = p.get("input_mean", inp.get("mean") if isinstance(inp, dict) else None)
        return Topology(preset, p["id"], shape, mean, towers, "mtrl-describe")
    raise TopologyError("mtrl-describe knows no preset %r" % preset)


def topology_from_describe(tool, preset):
    try:
        res = subprocess.run([tool, "--preset", preset, "--json"], capture_output=True, text=True,
                             timeout=60)
    except OSError as e:
        raise TopologyError("cannot run %s: %s" % (tool, e))
    if res.returncode != 0:
        raise TopologyError("%s --preset %s --json failed (%d): %s" % (tool, preset, res.returncode, res.stderr.strip()))
    try:
        doc = json.loads(res.stdout)
    except json.JSONDecodeError as e:
        raise TopologyError("%s printed no valid JSON: %s" % (tool, e))
    return topology_from_describe_json(doc, preset)


# --------------------------------------------------------------------------------------------
# Route 2: the preset table of nn/model/model.hpp, parsed (no build needed)


def _cxx_int_array(text, name):
    m = re.search(r"\b%s\s*=\s*\{([^}]*)\}" % re.escape(name), text)
    if not m:
        raise TopologyError("%s: %s not found" % (MODEL_HPP, name))
    return [int(v) for v in m.group(1).split(",") if v.strip()]


def _cxx_scalar(text, name):
    m = re.search(r"\b%s\s*=\s*([-+0-9.eE]+)f?\s*;" % re.escape(name), text)
    if not m:
        raise TopologyError("%s: %s not found" % (MODEL_HPP, name))
    return float(m.group(1).rstrip("f"))


def topology_from_header(preset, path=MODEL_HPP):
    with open(path, "r", encoding="utf-8") as f:
        text = f.read()
    presets = {}
    for m in re.finditer(r"constexpr\s+Preset\s+\w+\s*\{\s*\"(\w+)\"\s*,\s*(\d+)\s*,\s*(\d+)\s*,\s*(\d+)\s*,"
                         r"\s*\{([\d,\s]+)\}\s*,\s*\{([\d,\s]+)\}\s*\}", text):
        presets[m.group(1)] = dict(id=int(m.group(2)), h=int(m.group(3)), w=int(m.group(4)),
                                   conv=[int(v) for v in m.group(5).split(",")],
                                   dense=[int(v) for v in m.group(6).split(",")])
    if preset not in presets:
        raise TopologyError("preset %r not in %s (has %s)" % (preset, path, ", ".join(sorted(presets))))
    p = presets[preset]
    k = int(_cxx_scalar(text, "kKernelSize"))
    pool = int(_cxx_scalar(text, "kPoolSize"))
    cin = int(_cxx_scalar(text, "kInputChannels"))
    mean = _cxx_scalar(text, "kInputMean")
    heads = _cxx_int_array(text, "kTowerHeads")
    m = re.search(r"kOutputNames\s*=\s*\{([^}]*)\}", text)
    names = re.findall(r"\"(\w+)\"", m.group(1))
    m = re.search(r"kTowerPrefix\s*=\s*\{([^}]*)\}", text)
    prefixes = re.findall(r"\"(\w+)\"", m.group(1))
    m = re.search(r"kLayerNames\s*=\s*\{([^}]*)\}", text)
    lnames = re.findall(r"\"(\w+)\"", m.group(1))
    towers = []
    first = 0
    for t, prefix in enumerate(prefixes):
        cur = (p["h"], p["w"], cin)
        layers = []
        for i, cout in enumerate(p["conv"]):
            conv = (cur[0] - (k - 1), cur[1] - (k - 1), cout)
            pooled = (conv[0] // pool, conv[1] // pool, cout)
            layers.append(Layer(lnames[i], "conv_relu_pool", cur, conv, pooled, cout, (cout, k, k, cur[2])))
            cur = pooled
        widths = list(p["dense"]) + [heads[t]]
        for j, out in enumerate(widths):
            fin = cur[0] * cur[1] * cur[2]
            kind = "head" if j == len(widths) - 1 else "dense_relu"
            layers.append(Layer(lnames[len(p["conv"]) + j], kind, (1, 1, fin), (1, 1, out), (1, 1, out), out, (out, fin)))
            cur = (1, 1, out)
        towers.append((prefix, names[first:first + heads[t]], layers))
        first += heads[t]
    return Topology(preset, p["id"], (p["h"], p["w"], cin), mean, towers, "nn/model/model.hpp")


def load_topology(preset, describe=None):
    """describe: path to mtrl-describe, a JSON file it wrote, or None (nn/model/presets.json,
    else a built mtrl-describe, else nn/model/model.hpp)."""
    if describe is None and os.path.isfile(PRESETS_JSON):
        describe = PRESETS_JSON
    if describe and describe.endswith(".json"):
        with open(describe, "r", encoding="utf-8") as f:
            t = topology_from_describe_json(json.load(f), preset)
        t.source = os.path.relpath(describe, REPO_ROOT) if describe.startswith(REPO_ROOT) else describe
        return t
    tool = describe or find_describe_tool()
    if tool:
        return topology_from_describe(tool, preset)
    return topology_from_header(preset)


# --------------------------------------------------------------------------------------------
# PyTorch module


class Tower(nn.Module):
    def __init__(self, layers, dropout_after_first_dense):
        super().__init__()
        self.specs = layers
        self.convs = nn.ModuleList()
        self.denses = nn.ModuleList()
        for l in layers:
            if l.kind == "conv_relu_pool":
                cout, kh, kw, cin = l.weight_shape
                self.convs.append(nn.Conv2d(cin, cout, (kh, kw), stride=1, padding=0, bias=True))
            else:
                out, fin = l.weight_shape
                self.denses.append(nn.Linear(fin, out, bias=True))
        self.dropout = nn.Dropout(dropout_after_first_dense) if dropout_after_first_dense > 0 else None

    def forward(self, x):  # x: N,C,H,W
        for c in self.convs:
            x = torch.max_pool2d(torch.relu(c(x)), 2)
        x = x.permute(0, 2, 3, 1).reshape(x.shape[0], -1)   # HWC flatten, as the engines do
        n = len(self.denses)
        for i, d in enumerate(self.denses):
            x = d(x)
            if i < n - 1:
                x = torch.relu(x)
                if i == 0 and self.dropout is not None:
                    x = self.dropout(x)
        return x


class MTRL(nn.Module):
    """Input: float N,H,W,3 BGR pixels 0..255 (uint8 accepted). Output: N,7 (x,y,z,qw,qx,qy,qz)."""

    def __init__(self, topo):
        super().__init__()
        self.topo = topo
        self.towers = nn.ModuleList()
        for prefix, _, layers in topo.towers:
            self.towers.append(Tower(layers, ROT_DROPOUT if prefix == "rot" else 0.0))

    def forward(self, bgr_nhwc):
        x = bgr_nhwc.float() - self.topo.input_mean
        x = x.permute(0, 3, 1, 2)
        return torch.cat([t(x) for t in self.towers], dim=1)

    def named_tensors(self):
        """(file tensor name, numpy float32 array in file layout) for every weight and bias."""
        out = []
        for (prefix, _, layers), tower in zip(self.topo.towers, self.towers):
            ci = di = 0
            for l in layers:
                if l.kind == "conv_relu_pool":
                    m = tower.convs[ci]
                    ci += 1
                    w = m.weight.detach().permute(0, 2, 3, 1)          # OIHW -> OHWI
                else:
                    m = tower.denses[di]
                    di += 1
                    w = m.weight.detach()                                # {out, in}
                assert tuple(w.shape) == l.weight_shape, (l.name, tuple(w.shape), l.weight_shape)
                out.append(("%s.%s.weight" % (prefix, l.name), w.contiguous().numpy().astype("float32")))
                out.append(("%s.%s.bias" % (prefix, l.name), m.bias.detach().contiguous().numpy().astype("float32")))
        return out

    def set_head_bias(self, values):
        """Starts each head at a typical label value (e.g. the training median), with its
        weights shrunk so the untrained network starts near that constant predictor."""
        i = 0
        for tower in self.towers:
            head = tower.denses[-1]
            n = head.out_features
            with torch.no_grad():
                head.bias.copy_(torch.as_tensor(values[i:i + n], dtype=head.bias.dtype))
                head.weight.mul_(HEAD_INIT_SCALE)
            i += n


class PilotNet(nn.Module):
    """Single-tower comparator in the spirit of PilotNet (Bojarski et al. 2016): one CNN trunk
    regresses all seven outputs end to end, where MTRL gives position and rotation separate
    towers. Built from MTRL's layer kinds so the int8 engine runs it: the trunk is the preset's
    tower (conv3x3+ReLU+maxpool x3, dense+ReLU x3) with one 7-wide linear head, no dropout.

    Export writes the trunk into BOTH towers of the two-tower file (the position tower's head
    keeps rows x,y,z, the rotation tower's qw,qx,qy,qz): the same function as the single tower,
    at twice its inference compute (the engine runs the trunk twice). Same input/output
    interface as MTRL."""

    ARCH = "pilotnet"

    def __init__(self, topo):
        super().__init__()
        self.topo = topo
        prefix, _, layers = topo.towers[0]
        for _, _, other in topo.towers[1:]:
            if [l.weight_shape for l in other[:-1]] != [l.weight_shape for l in layers[:-1]]:
                raise TopologyError("preset %s: towers differ below the heads; one trunk cannot fill both" % topo.preset)
        n_out = len(topo.output_names)
        head = layers[-1]
        fin = head.weight_shape[1]
        trunk = list(layers[:-1]) + [Layer(head.name, head.kind, head.in_shape, (1, 1, n_out), (1, 1, n_out),
                                           n_out, (n_out, fin))]
        self.trunk = Tower(trunk, 0.0)

    def forward(self, bgr_nhwc):
        x = bgr_nhwc.float() - self.topo.input_mean
        return self.trunk(x.permute(0, 3, 1, 2))

    def named_tensors(self):
        """The trunk's weights under both towers' names; the 7-row head split between them."""
        out = []
        row = 0
        for prefix, names, layers in self.topo.towers:
            ci = di = 0
            for l in layers:
                if l.kind == "conv_relu_pool":
                    m = self.trunk.convs[ci]
                    ci += 1
                    w, b = m.weight.detach().permute(0, 2, 3, 1), m.bias.detach()
                else:
                    m = self.trunk.denses[di]
                    di += 1
                    w, b = m.weight.detach(), m.bias.detach()
                    if l.kind == "head":
                        w, b = w[row:row + len(names)], b[row:row + len(names)]
                assert tuple(w.shape) == l.weight_shape, (l.name, tuple(w.shape), l.weight_shape)
                out.append(("%s.%s.weight" % (prefix, l.name), w.contiguous().numpy().astype("float32")))
                out.append(("%s.%s.bias" % (prefix, l.name), b.contiguous().numpy().astype("float32")))
            row += len(names)
        return out

    def set_head_bias(self, values):
        head = self.trunk.denses[-1]
        with torch.no_grad():
            head.bias.copy_(torch.as_tensor(values, dtype=head.bias.dtype))
            head.weight.mul_(HEAD_INIT_SCALE)


ARCHS = ("mtrl", "pilotnet")


def build(arch, topo):
    """The network named by --arch ("mtrl": the paper's two towers; "pilotnet": one trunk)."""
    if arch == "mtrl":
        return MTRL(topo)
    if arch == "pilotnet":
        return PilotNet(topo)
    raise TopologyError("unknown --arch %r (known: %s)" % (arch, ", ".join(ARCHS)))


def loss_weights(output_names):
    return torch.tensor([LOSS_WEIGHT_QX if n == "qx" else LOSS_WEIGHT for n in output_names])


def weighted_l1(pred, target, weights):
    """Paper's loss: mean over the batch of sum_i w_i |pred_i - target_i|."""
    return ((pred - target).abs() * weights).sum(dim=1).mean()


if __name__ == "__main__":
    import sys
    name = sys.argv[1] if len(sys.argv) > 1 else "f405"
    t = load_topology(name, sys.argv[2] if len(sys.argv) > 2 else None)
    print("preset %s (id %d) from %s: input %s, %d parameters" % (t.preset, t.preset_id, t.source, t.input_shape, t.parameters()))
    for prefix, outs, layers in t.towers:
        for l in layers:
            print("  %s.%-6s %-15s in %-16s out %-14s w %s" % (prefix, l.name, l.kind, l.in_shape, l.out, l.weight_shape))
