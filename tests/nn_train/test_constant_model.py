#!/usr/bin/python3
"""mtrl-constant-model writes a valid int8 model (the "fly forward" baseline) whose outputs are
the given constants on any frame: run by mtrl-infer's optimised and reference int8 engines on
noise, black and white frames; every weight tensor in the file is zero; bad --values rejected.
usage: test_constant_model.py MTRL_CONSTANT_MODEL MTRL_INFER
"""

import json
import os
import shutil
import sys

import nntest

nntest.need_torch()
import numpy as np  # noqa: E402
import dataset as ds  # noqa: E402
import export  # noqa: E402

tool = sys.argv[1] if len(sys.argv) > 1 else ""
infer = sys.argv[2] if len(sys.argv) > 2 else ""
nntest.need_tool(tool, "mtrl-constant-model")
nntest.need_tool(infer, "mtrl-infer")
work = nntest.workdir("constant")
names = ["x", "y", "z", "qw", "qx", "qy", "qz"]
rng = np.random.default_rng(8)
frames = {"noise": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
          "black": np.zeros((64, 64, 3), np.uint8), "white": np.full((64, 64, 3), 255, np.uint8)}
for k, f in frames.items():
    ds.write_ppm(os.path.join(work, k + ".ppm"), f)

s = 0.5 ** 0.5
for label, args, want in (("default (fly forward)", [], [0.05, 0, 0, 1, 0, 0, 0]),
                          ("custom", ["--values", "-0.02,0.01,-0.003,%r,0,0,%r" % (s, s)], [-0.02, 0.01, -0.003, s, 0, 0, s])):
    out = os.path.join(work, "c.mtrl")
    nntest.run([tool, "--preset", "f405", "--out", out] + args)
    header, tensors = export.read_model(out)
    nntest.check(header["kind"] != 0 and all(np.count_nonzero(v) == 0 for n, v in tensors.items()
                                             if v is not None and n.endswith(".weight")),
                 "%s: int8 file, every weight zero" % label)
    for engine in ("optimised", "reference"):
        for k in frames:
            r = nntest.run([infer, "--model", out, "--image", os.path.join(work, k + ".ppm"), "--engine", engine, "--json"])
            got = json.loads(r.stdout)["outputs"]
            err = max(abs(got[n] - w) for n, w in zip(names, want))
            if err > 2e-6:
                nntest.fail("%s, %s engine, %s frame: outputs %s, wanted %s" % (label, engine, k, got, want))
    nntest.check(True, "%s: outputs %s on noise/black/white with both int8 engines" % (label, want))

for bad, what in (("1,2,3", "needs 7"), ("0.05,0,0,0.5,0,0,0", "norm"), ("0.05,x,0,1,0,0,0", "y is 'x'"),
                  ("0.05,0,0,1,0,0,0,1", "more than 7"), ("5000,0,0,1,0,0,0", "outside"), ("nan,0,0,1,0,0,0", "x is nan")):
    r = nntest.run([tool, "--preset", "f405", "--out", os.path.join(work, "bad.mtrl"), "--values", bad], expect_rc=2)
    nntest.check(what in r.stderr and not os.path.exists(os.path.join(work, "bad.mtrl")),
                 "--values %s rejected: %s" % (bad, r.stderr.splitlines()[0]))
r = nntest.run([tool, "--preset", "f999", "--out", os.path.join(work, "bad.mtrl")], expect_rc=2)
nntest.check("unknown preset" in r.stderr, "unknown preset rejected")
shutil.rmtree(work)
print("PASS")
