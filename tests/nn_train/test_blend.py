#!/usr/bin/python3
"""nn/train/blend.py: int8 files dequantise to the network they hold, canonicalisation keeps the
function and removes the equaliser's per-channel scaling, and bad input is named.

- The shipped forest model dequantised: the C++ float engine on it gives the int8 engine's
  outputs (mtrl-compare, mean error under 3 % of the outputs' range over 6 s of flight; the
  activations' rounding gives 0.2-1.5 %).
- Canonicalising leaves the function unchanged (float engine, both files, 1e-4 of range).
- The same float model quantised twice, with equalisation off and at 16 (different per-channel
  scales in the two files): raw dequantised weights differ a lot, canonical ones barely; the
  blend of the two at 0.5 stays the same network (under 3 %).
- --checkpoint writes a train.py checkpoint of the same network: PyTorch on it gives the C++
  float engine's outputs on the float file, and `train.py --init` accepts it and trains.
- A float file, a bad --alpha and a truncated file exit 2 with the reason.

Frames: 6 s of an unseen forest world (canopy-collect, seed 151), the domain the model was
calibrated on.

usage: test_blend.py MTRL_QUANTIZE MTRL_COMPARE MTRL_INFER CANOPY_COLLECT
"""

import json
import os
import shutil
import sys

import nntest

nntest.need_torch()
import numpy as np  # noqa: E402

import blend  # noqa: E402
import dataset as ds  # noqa: E402
import model as mdl  # noqa: E402

quantize, compare, infer, collect = (sys.argv[1:5] + [""] * 4)[:4]
nntest.need_tool(collect, "canopy-collect")
nntest.need_tool(quantize, "mtrl-quantize")
nntest.need_tool(compare, "mtrl-compare")
nntest.need_tool(infer, "mtrl-infer")
shipped = os.path.join(nntest.REPO, "nn", "models", "f405_forest_int8.mtrl")
quick = os.environ.get("NN_TRAIN_QUICK") == "1"
FRAMES = 60 if quick else 120
work = nntest.workdir("blend")
frames = os.path.join(work, "frames")
nntest.run([collect, "--env", "forest", "--seed", "151", "--minutes", "%g" % (FRAMES / 20.0 / 60.0), "--size", "64x64",
            "--layout", "ppm", "--quiet", "--out", frames], timeout=300)
data = ds.Dataset(frames)
FRAMES = len(data.files)   # labelled frames: one fewer than rendered


def write(path, topo, t):
    with open(path, "wb") as f:
        f.write(blend.float_model_bytes(topo, t))


def compare_json(float_path, int8_path):
    r = nntest.run([compare, "--float", float_path, "--int8", int8_path, "--data", frames, "--frames", str(FRAMES),
                    "--json"], timeout=300)
    return json.loads(r.stdout)


def mean_errors(doc):
    return {n: round(o["mean_err_percent_of_range"], 3) for n, o in doc["outputs"].items()}


def outputs(path):
    res = []
    for f in data.files[::max(1, len(data.files) // 10)]:
        r = nntest.run([infer, "--model", path, "--image", os.path.join(data.frames_path, f), "--json"])
        res.append([v for _, v in sorted(json.loads(r.stdout)["outputs"].items())])
    return np.array(res)


# 1. Dequantised shipped model = its int8 network.
topo, raw = blend.read_int8(shipped)
deq = os.path.join(work, "deq.mtrl")
write(deq, topo, raw)
errs = mean_errors(compare_json(deq, shipped))
print("dequantised vs int8, mean %% of range: %s" % errs)
nntest.check(len(errs) == 7 and max(errs.values()) < 3.0,
             "dequantised float model matches the int8 file (mean error < 3 %% on every output: %s)" % errs)

# 2. Canonical form: same function.
canon = blend.canonicalise(topo, raw)
can = os.path.join(work, "canon.mtrl")
write(can, topo, canon)
a, b = outputs(deq), outputs(can)
span = np.maximum(a.max(axis=0) - a.min(axis=0), 1e-6)
worst = float((np.abs(a - b) / span).max())
nntest.check(a.shape[0] >= 5 and worst < 1e-4, "canonicalising keeps the function (worst %.2e of range)" % worst)
w1 = canon["pos.conv1.weight"].reshape(canon["pos.conv1.weight"].shape[0], -1)
norms = np.sqrt((w1 ** 2).sum(axis=1) + canon["pos.conv1.bias"] ** 2)
nntest.check(np.allclose(norms[norms > 0], 1.0, atol=1e-9), "canonical rows have unit norm")

# 3. One float model, two equalisations.
q0, q16 = os.path.join(work, "q0.mtrl"), os.path.join(work, "q16.mtrl")
for eq, out in (("0", q0), ("16", q16)):
    nntest.run([quantize, "--model", deq, "--calib", frames, "--frames", str(FRAMES), "--rounding", "nearest",
                "--equalize", eq, "--out", out, "--quiet"], timeout=300)
_, r0 = blend.read_int8(q0)
_, r16 = blend.read_int8(q16)


def layer_diff(x, y):
    """Worst relative difference of a layer's weights and bias taken together (the bias alone
    is small and moved by mtrl-quantize's bias correction, differently per equalisation)."""
    worst = 0.0
    for n in x:
        if n.endswith(".weight"):
            b = n[:-len("weight")] + "bias"
            vx = np.concatenate([x[n].ravel(), x[b].ravel()])
            vy = np.concatenate([y[n].ravel(), y[b].ravel()])
            worst = max(worst, float(np.linalg.norm(vx - vy) / np.linalg.norm(vy)))
    return worst


raw_diff = layer_diff(r0, r16)
canon_diff = layer_diff(blend.canonicalise(topo, r0), blend.canonicalise(topo, r16))
print("relative weight difference of the two equalisations: raw %.3f, canonical %.3f" % (raw_diff, canon_diff))
nntest.check(raw_diff > 0.2, "the equaliser rescaled channels (raw weights differ by %.3f)" % raw_diff)
nntest.check(canon_diff < 0.15 and canon_diff < raw_diff / 5,
             "canonical weights agree (%.3f; raw %.3f)" % (canon_diff, raw_diff))
mid = os.path.join(work, "mid.mtrl")
nntest.py("blend.py", "--a", q0, "--b", q16, "--alpha", "0.5", "--out", mid)
errs = mean_errors(compare_json(mid, q16))
nntest.check(max(errs.values()) < 3.0, "the blend of two equalisations is the same network (%s)" % errs)

# 4. A train.py checkpoint of the same network, accepted by --init.
import torch  # noqa: E402
import train  # noqa: E402
fl, ck = os.path.join(work, "ck.mtrl"), os.path.join(work, "ck.pt")
r = nntest.py("blend.py", "--a", shipped, "--out", fl, "--checkpoint", ck)
nntest.check("train.py checkpoint" in r.stdout, "the checkpoint is announced: %r" % r.stdout.strip())
init = train.load_init(ck, topo, "mtrl", "heading")
net = mdl.build("mtrl", topo)
net.load_state_dict(init["model"])
net.eval()
rows = list(range(0, len(data.files), max(1, len(data.files) // 8)))
with torch.no_grad():
    torch_out = net(torch.from_numpy(np.ascontiguousarray(data.images(rows)))).numpy().astype(np.float64)
engine_out = []
for i in rows:
    r = nntest.run([infer, "--model", fl, "--image", os.path.join(data.frames_path, data.files[i]), "--json"])
    o = json.loads(r.stdout)["outputs"]
    engine_out.append([o[n] for n in topo.output_names])
engine_out = np.array(engine_out)
span = np.maximum(engine_out.max(axis=0) - engine_out.min(axis=0), 1e-6)
worst = float((np.abs(torch_out - engine_out) / span).max())
nntest.check(worst < 1e-2, "PyTorch on the checkpoint = float engine on the file (worst %.2e of range)" % worst)
r = nntest.py("train.py", "--data", frames, "--run", os.path.join(work, "run"), "--init", ck, "--labels", "heading",
              "--epochs", "1", "--max-steps", "2", "--threads", "1", "--batch", "8", "--ckpt-every", "1", timeout=300)
nntest.check("weights from" in r.stdout, "train.py --init takes the checkpoint: %r" % r.stdout.strip()[-300:])
r = nntest.py("train.py", "--data", frames, "--run", os.path.join(work, "run_w"), "--init", ck, "--labels", "world",
              "--epochs", "1", "--max-steps", "1", "--threads", "1", expect_rc=None, timeout=300)
nntest.check(r.returncode != 0 and "label_frame" in r.stderr,
             "a run in another label frame refuses it: %r" % r.stderr.strip()[-200:])

# 5. Bad input.
r = nntest.py("blend.py", "--a", deq, "--out", os.path.join(work, "x.mtrl"), expect_rc=2)
nntest.check("not int8" in r.stderr, "a float file is refused by name: %r" % r.stderr.strip())
r = nntest.py("blend.py", "--a", shipped, "--b", q0, "--alpha", "1.5", "--out", os.path.join(work, "x.mtrl"),
              expect_rc=2)
nntest.check("--alpha" in r.stderr and "outside 0..1" in r.stderr, "alpha outside 0..1 named: %r" % r.stderr.strip())
cut = os.path.join(work, "cut.mtrl")
with open(shipped, "rb") as f, open(cut, "wb") as g:
    g.write(f.read()[:1000])
r = nntest.py("blend.py", "--a", cut, "--out", os.path.join(work, "x.mtrl"), expect_rc=2)
nntest.check("cut.mtrl" in r.stderr and "file_bytes" in r.stderr, "a truncated file named: %r" % r.stderr.strip())
nntest.check(not os.path.exists(os.path.join(work, "x.mtrl")), "nothing written on error")
shutil.rmtree(work)
print("PASS")
