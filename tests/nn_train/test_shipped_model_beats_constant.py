#!/usr/bin/python3
"""The shipped int8 f405 model (nn/models/f405_synthetic_int8.mtrl) has learned something: on
freshly generated synthetic frames (a seed it never saw) its paper loss, computed from
`mtrl-infer --json` outputs, is lower than that of the best constant predictor (the labels'
median), and its outputs are finite with a unit-ish quaternion.

usage: test_shipped_model_beats_constant.py MTRL_INFER
"""

import json
import math
import os
import shutil
import sys

import nntest

try:
    import numpy as np
except ImportError as e:
    print("SKIPPED: numpy not importable (%s); install the Debian package python3-numpy" % e)
    sys.exit(nntest.SKIP)
import dataset as ds  # noqa: E402

FRAMES = 40
infer = sys.argv[1] if len(sys.argv) > 1 else ""
nntest.need_tool(infer, "mtrl-infer")
model = os.path.join(nntest.REPO, "nn", "models", "f405_synthetic_int8.mtrl")
if not os.path.isfile(model):
    print("SKIPPED: no shipped model at nn/models/f405_synthetic_int8.mtrl")
    sys.exit(nntest.SKIP)
work = nntest.workdir("shipped")
nntest.py("make_synthetic.py", "--frames", str(FRAMES), "--size", "64", "--seed", "777", "--out", os.path.join(work, "d"),
          "--layout", "ppm", "--quiet")
data = ds.Dataset(os.path.join(work, "d"))
pred = []
for i in range(FRAMES):
    r = nntest.run([infer, "--model", model, "--image", os.path.join(data.frames_path, data.files[i]), "--json"])
    out = json.loads(r.stdout)
    pred.append([out["outputs"][n] for n in ds.LABEL_COLUMNS])
pred = np.array(pred)
lab = data.labels.astype(np.float64)
w = np.array([0.1, 0.1, 0.1, 0.1, 0.05, 0.1, 0.1])
loss_model = float((np.abs(pred - lab) * w).sum(axis=1).mean())
loss_const = float((np.abs(np.median(lab, axis=0) - lab) * w).sum(axis=1).mean())
nntest.check(out["kind"] == "int8", "the shipped model is int8")
nntest.check(np.isfinite(pred).all(), "all outputs finite")
qn = np.sqrt((pred[:, 3:] ** 2).sum(axis=1))
nntest.check(np.abs(qn - 1).max() < 0.1, "predicted quaternions have norm 1 within 0.1 (worst %.3f)" % qn[np.argmax(np.abs(qn - 1))])
nntest.check(loss_model < 0.8 * loss_const,
             "paper loss %.5f on unseen frames < 0.8 x constant predictor's %.5f" % (loss_model, loss_const))
shutil.rmtree(work)
print("PASS")
