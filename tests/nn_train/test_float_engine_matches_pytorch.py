#!/usr/bin/python3
"""The C++ float reference engine computes what PyTorch computes on the same exported weights:
every output within 1e-4 relative (|c - t| <= 1e-4 * max(|t|, 1e-3)) on every frame.

Weights: a PyTorch MTRL (f405 preset) with its default init and random biases, exported by
nn/train/export.py; frames: synthetic scenes, noise, black and white, written as PPM; the C++
side is `mtrl-infer --json`. Everything is generated in this run.
usage: test_float_engine_matches_pytorch.py MTRL_INFER [MTRL_DESCRIBE]
"""

import json
import os
import shutil
import sys

import nntest

nntest.need_torch()
import numpy as np  # noqa: E402
import torch  # noqa: E402
import dataset as ds  # noqa: E402
import export  # noqa: E402
import model as mdl  # noqa: E402

REL_TOL = 1e-4
FLOOR = 1e-3
infer = sys.argv[1] if len(sys.argv) > 1 else ""
nntest.need_tool(infer, "mtrl-infer")
describe = sys.argv[2] if len(sys.argv) > 2 else None

work = nntest.workdir("float")
torch.manual_seed(7)
topo = mdl.load_topology("f405", describe)
net = mdl.MTRL(topo).eval()
with torch.no_grad():
    for p in net.parameters():
        if p.dim() == 1:
            p.copy_(torch.randn_like(p) * 0.1)
model_path = os.path.join(work, "float.mtrl")
export.export_model(net, model_path)

h, w, _ = topo.input_shape
data = os.path.join(work, "synth")
nntest.py("make_synthetic.py", "--frames", "4", "--size", str(w), "--seed", "9", "--out", data, "--quiet")
frames = list(ds.Dataset(data).images(range(4)))
rng = np.random.default_rng(3)
frames.append(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
frames.append(np.zeros((h, w, 3), np.uint8))
frames.append(np.full((h, w, 3), 255, np.uint8))

with torch.no_grad():
    ref = net(torch.from_numpy(np.stack(frames))).numpy()
worst = 0.0
for i, f in enumerate(frames):
    ppm = os.path.join(work, "f%d.ppm" % i)
    ds.write_ppm(ppm, f)
    r = nntest.run([infer, "--model", model_path, "--image", ppm, "--json"])
    out = json.loads(r.stdout)["outputs"]
    for j, name in enumerate(topo.output_names):
        c, t = float(out[name]), float(ref[i, j])
        rel = abs(c - t) / max(abs(t), FLOOR)
        worst = max(worst, rel)
        if rel > REL_TOL:
            nntest.fail("frame %d %s: C++ %.9g vs PyTorch %.9g (relative %.3g > %g)" % (i, name, c, t, rel, REL_TOL))
nntest.check(worst <= REL_TOL, "%d frames x 7 outputs: worst relative difference %.3g <= %g" % (len(frames), worst, REL_TOL))
nntest.check(np.abs(ref).max() > 1e-2 and np.ptp(ref, axis=0).min() > 0, "outputs are non-trivial and vary with the frame")
shutil.rmtree(work)
print("PASS")
