#!/usr/bin/python3
"""The shipped forest models (nn/models/f405_forest_int8.mtrl, MTRL, and
f405_pilotnet_forest_int8.mtrl, the PilotNet-style comparator) have learned something about
forest flight: on frames of a forest world none of them saw (canopy-collect, world seed 150;
training used 1-8, validation 101-102) their paper loss against heading-frame labels, from
`mtrl-infer --json`, is below that of the shipped "fly forward" constant model
(f405_forward_int8.mtrl, run through the same engine). Outputs finite, quaternions unit-ish.
usage: test_forest_models_beat_forward.py CANOPY_COLLECT MTRL_INFER
"""

import json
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
import labels as lab  # noqa: E402

SAMPLES = 60        # frames sent through mtrl-infer per model, spread over the flight
MARGIN = 0.95       # model loss must be below this fraction of the constant model's
collect = sys.argv[1] if len(sys.argv) > 1 else ""
infer = sys.argv[2] if len(sys.argv) > 2 else ""
nntest.need_tool(collect, "canopy-collect")
nntest.need_tool(infer, "mtrl-infer")
models_dir = os.path.join(nntest.REPO, "nn", "models")
forward = os.path.join(models_dir, "f405_forward_int8.mtrl")
trained = [m for m in ("f405_forest_int8.mtrl", "f405_pilotnet_forest_int8.mtrl") if os.path.isfile(os.path.join(models_dir, m))]
if not os.path.isfile(forward) or not trained:
    print("SKIPPED: shipped models missing in nn/models (need f405_forward_int8.mtrl and a forest model)")
    sys.exit(nntest.SKIP)

work = nntest.workdir("forest_models")
data = os.path.join(work, "d")
nntest.run([collect, "--env", "forest", "--seed", "150", "--minutes", "0.5", "--layout", "ppm", "--quiet", "--out", data],
           timeout=120)
d = ds.Dataset(data)
rows = np.linspace(0, len(d) - 1, SAMPLES).astype(int)
y = lab.to_heading_frame(d.labels, d.columns["yaw_deg"])[rows].astype(np.float64)
w = np.array([0.1, 0.1, 0.1, 0.1, 0.05, 0.1, 0.1])


def predict(model):
    out = []
    for i in rows:
        r = nntest.run([infer, "--model", model, "--image", os.path.join(d.frames_path, d.files[i]), "--json"])
        o = json.loads(r.stdout)["outputs"]
        out.append([o[n] for n in ds.LABEL_COLUMNS])
    return np.array(out)


p_fwd = predict(forward)
loss_fwd = float((np.abs(p_fwd - y) * w).sum(axis=1).mean())
for name in trained:
    p = predict(os.path.join(models_dir, name))
    qn = np.sqrt((p[:, 3:] ** 2).sum(axis=1))
    nntest.check(np.isfinite(p).all() and np.abs(qn - 1).max() < 0.05, "%s: outputs finite, |q| within 0.05 of 1" % name)
    loss = float((np.abs(p - y) * w).sum(axis=1).mean())
    nntest.check(loss < MARGIN * loss_fwd, "%s: loss %.5f on %d unseen forest frames < %.2f x fly-forward's %.5f"
                 % (name, loss, SAMPLES, MARGIN, loss_fwd))
shutil.rmtree(work)
print("PASS")
