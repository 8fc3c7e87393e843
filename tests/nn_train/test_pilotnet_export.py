#!/usr/bin/python3
"""The PilotNet-style comparator (model.PilotNet, train.py --arch pilotnet): one trunk, seven
outputs, exported into the two-tower model file by writing the trunk into both towers.

Checks: both towers of the file hold the same conv/dense weights, the heads split the trunk's
7-row head (x,y,z | qw,qx,qy,qz); the C++ float engine (`mtrl-infer --json`) on that file gives
the PyTorch single-tower outputs (<= 1e-4 relative); train.py --arch pilotnet trains and its
checkpoint exports (export.py reads the arch from it); --resume with another --arch is refused.
usage: test_pilotnet_export.py MTRL_INFER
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
work = nntest.workdir("pilotnet")

torch.manual_seed(5)
topo = mdl.load_topology("f405")
net = mdl.PilotNet(topo).eval()
with torch.no_grad():
    for p in net.parameters():
        if p.dim() == 1:
            p.copy_(torch.randn_like(p) * 0.1)
n_mtrl = sum(p.numel() for p in mdl.MTRL(topo).parameters())
n_pn = sum(p.numel() for p in net.parameters())
nntest.check(n_pn < 0.6 * n_mtrl, "one trunk: %d parameters vs MTRL's %d" % (n_pn, n_mtrl))
path = os.path.join(work, "pilotnet.mtrl")
export.export_model(net, path)
_, t = export.read_model(path)
(pa, pn, pl), (ra, rn, rl) = topo.towers
for lp, lr in zip(pl[:-1], rl[:-1]):
    for suffix in ("weight", "bias"):
        a, b = t["%s.%s.%s" % (pa, lp.name, suffix)], t["%s.%s.%s" % (ra, lr.name, suffix)]
        if not np.array_equal(a, b):
            nntest.fail("%s.%s differs between the towers" % (lp.name, suffix))
nntest.check(True, "conv and dense layers identical in both towers (%d layers)" % (len(pl) - 1))
hw = net.trunk.denses[-1].weight.detach().numpy()
heads = np.concatenate([t["%s.%s.weight" % (pa, pl[-1].name)], t["%s.%s.weight" % (ra, rl[-1].name)]])
nntest.check(np.array_equal(heads, hw), "the two heads are the trunk head's rows %s | %s" % (pn, rn))

h, w, _ = topo.input_shape
data = os.path.join(work, "synth")
nntest.py("make_synthetic.py", "--frames", "3", "--size", str(w), "--seed", "4", "--out", data, "--quiet")
frames = list(ds.Dataset(data).images(range(3)))
frames.append(np.random.default_rng(2).integers(0, 256, (h, w, 3), dtype=np.uint8))
with torch.no_grad():
    ref = net(torch.from_numpy(np.stack(frames))).numpy()
worst = 0.0
for i, f in enumerate(frames):
    ppm = os.path.join(work, "f%d.ppm" % i)
    ds.write_ppm(ppm, f)
    out = json.loads(nntest.run([infer, "--model", path, "--image", ppm, "--json"]).stdout)["outputs"]
    for j, name in enumerate(topo.output_names):
        worst = max(worst, abs(float(out[name]) - ref[i, j]) / max(abs(ref[i, j]), FLOOR))
nntest.check(worst <= REL_TOL, "C++ float engine on the two-tower file = PyTorch single tower (worst %.3g)" % worst)
nntest.check(np.ptp(ref, axis=0).min() > 0, "outputs vary with the frame")

run = os.path.join(work, "run")
nntest.py("train.py", "--data", data, "--val", data, "--run", run, "--arch", "pilotnet", "--threads", "1")
hist = json.load(open(os.path.join(run, "history.json")))
nntest.check(hist["arch"] == "pilotnet" and hist["parameters"] == n_pn, "history records arch pilotnet, %d parameters" % n_pn)
out = os.path.join(work, "trained.mtrl")
r = nntest.py("export.py", "--checkpoint", os.path.join(run, "checkpoint.pt"), "--out", out)
nntest.check("pilotnet" in r.stdout and os.path.isfile(out), "export.py exports a pilotnet checkpoint: " + r.stdout.strip())
r = nntest.py("train.py", "--data", data, "--val", data, "--run", run, "--arch", "mtrl", "--epochs", "2", "--resume",
              expect_rc=1)
nntest.check("arch" in r.stderr, "--resume with another --arch is refused: " + r.stderr.strip())
shutil.rmtree(work)
print("PASS")
