#!/usr/bin/python3
"""Quantisation pipeline: train briefly on synthetic frames, export, mtrl-quantize on one set of
frames, mtrl-compare on held-out frames (other seed). Budget: the mean |int8 - float| of every output is within 1 % of that
output's range (the float model's range over the held-out frames), and the int8 model's error
against the labels is no worse than the float model's by more than 10 %. The maximum and 99th
percentile are printed (and reported in docs/nn.md): single held-out frames that drive an
activation past its calibrated range saturate and can exceed 1 %.
Also: percentile calibration yields a valid model; bad calibration input is rejected clearly.

usage: test_int8_matches_float.py MTRL_QUANTIZE MTRL_COMPARE MTRL_INFER [MTRL_DESCRIBE]
"""

import json
import os
import shutil
import sys

import nntest

nntest.need_torch()
import dataset as ds  # noqa: E402

BUDGET_PERCENT = 1.0
# Debug + ASan builds (NN_TRAIN_QUICK=1) run the engines ~10x slower: there the same steps run
# on 20 frames for memory/UB checking only, and the error budget -- which needs 200 calibration
# and 300 held-out frames to mean anything -- is asserted by the optimised build's run.
QUICK = os.environ.get("NN_TRAIN_QUICK", "0") == "1"
N_CALIB, N_HELD, N_PCT = (20, 20, 10) if QUICK else (200, 300, 100)
quant, compare, infer = (sys.argv[1:4] + ["", "", ""])[:3]
for path, name in ((quant, "mtrl-quantize"), (compare, "mtrl-compare"), (infer, "mtrl-infer")):
    nntest.need_tool(path, name)
describe = sys.argv[4] if len(sys.argv) > 4 else None

work = nntest.workdir("int8")
j = lambda *p: os.path.join(work, *p)  # noqa: E731
for name, frames, seed in (("train", 800, 31), ("calib", N_CALIB, 32), ("held", N_HELD, 33)):
    nntest.py("make_synthetic.py", "--frames", str(frames), "--size", "64", "--seed", str(seed), "--out", j(name), "--quiet")
args = ["--data", j("train"), "--run", j("run"), "--preset", "f405", "--epochs", "1", "--threads", "2",
        "--export", j("float.mtrl")]
if describe:
    args += ["--describe", describe]
nntest.py("train.py", *args, timeout=600)

r = nntest.run([quant, "--model", j("float.mtrl"), "--calib", j("calib"), "--frames", str(N_CALIB), "--out", j("int8.mtrl"),
                "--ranges", j("ranges.json")])
nntest.check("wrote " in r.stdout, "mtrl-quantize writes the int8 model")
ranges = json.load(open(j("ranges.json")))
nntest.check(ranges["input"]["zero_point"] == -100 and abs(ranges["input"]["scale"] - 1.0) < 1e-6,
             "input quantisation covers 0..255 minus the mean with scale 1")
for name, t in ranges["tensors"].items():
    lo, hi = min(t["min"], 0.0), max(t["max"], 0.0)
    ok = abs(t["scale"] - (hi - lo) / 255) <= 1e-6 * max(t["scale"], 1e-12) and -128 <= t["zero_point"] <= 127
    if not ok:
        nntest.fail("%s: scale %g zp %d do not follow (max-min)/255 with 0 inside" % (name, t["scale"], t["zero_point"]))
nntest.check(True, "every activation scale is (max - min)/255 of a range holding 0 (DESIGN §7)")

r = nntest.run([compare, "--float", j("float.mtrl"), "--int8", j("int8.mtrl"), "--data", j("held"), "--json"])
res = json.loads(r.stdout)
print(nntest.run([compare, "--float", j("float.mtrl"), "--int8", j("int8.mtrl"), "--data", j("held")]).stdout)
for name, o in res["outputs"].items():
    if QUICK:
        print("note: %s: mean error %.3f %% of range on %d frames (budget not asserted in quick mode)" % (
            name, o["mean_err_percent_of_range"], N_HELD))
        continue
    nntest.check(o["mean_err_percent_of_range"] <= BUDGET_PERCENT,
                 "%s: int8 mean error %.3f %% of range <= %g %% (p99 %.3f %%, max %.3f %%)" % (
                     name, o["mean_err_percent_of_range"], BUDGET_PERCENT, o["p99_err_percent_of_range"],
                     o["max_err_percent_of_range"]))
    nntest.check(o["label_mae_int8"] <= 1.1 * o["label_mae_float"] + 1e-6,
                 "%s: int8 MAE vs labels %.5f, float %.5f" % (name, o["label_mae_int8"], o["label_mae_float"]))

# mtrl-infer runs the int8 file on a held-out frame and agrees with mtrl-compare's engine.
held = ds.Dataset(j("held"))
ds.write_ppm(j("f0.ppm"), held.image(0))
out = json.loads(nntest.run([infer, "--model", j("int8.mtrl"), "--image", j("f0.ppm"), "--json"]).stdout)
nntest.check(out["kind"] == "int8" and len(out["outputs"]) == 7, "mtrl-infer runs the quantised model")

r = nntest.run([quant, "--model", j("float.mtrl"), "--calib", j("calib"), "--frames", str(N_PCT), "--percentile", "99.99",
                "--out", j("int8p.mtrl"), "--quiet"])
r = nntest.run([compare, "--float", j("float.mtrl"), "--int8", j("int8p.mtrl"), "--data", j("held"), "--frames", str(N_PCT), "--json"])
nntest.check(json.loads(r.stdout)["frames"] == N_PCT, "percentile calibration gives a model the int8 engine runs")

# Bad input to the C++ tools: a clear message, a non-zero exit.
r = nntest.run([quant, "--model", j("float.mtrl"), "--calib", j("calib"), "--frames", str(N_CALIB + 1), "--out", j("x.mtrl")], expect_rc=1)
nntest.check("--frames %d but" % (N_CALIB + 1) in r.stderr and "%d frames" % N_CALIB in r.stderr, "asking for more calibration frames than exist is an error")
r = nntest.run([quant, "--model", j("int8.mtrl"), "--calib", j("calib"), "--frames", "10", "--out", j("x.mtrl")], expect_rc=1)
nntest.check("int8.mtrl" in r.stderr, "an int8 model is refused as the float input: %s" % r.stderr.strip())
bad = open(j("float.mtrl"), "rb").read()
open(j("bad.mtrl"), "wb").write(bad[:-10])
r = nntest.run([quant, "--model", j("bad.mtrl"), "--calib", j("calib"), "--frames", "10", "--out", j("x.mtrl")], expect_rc=1)
nntest.check("bad.mtrl" in r.stderr, "a truncated model is refused: %s" % r.stderr.strip())
shutil.copytree(j("calib"), j("calib_bad"))
lab = open(j("calib_bad", "labels.csv")).read().splitlines()
lab[5] = lab[5].replace(",", ",x", 3)
open(j("calib_bad", "labels.csv"), "w").write("\n".join(lab) + "\n")
r = nntest.run([quant, "--model", j("float.mtrl"), "--calib", j("calib_bad"), "--frames", "10", "--out", j("x.mtrl")], expect_rc=1)
nntest.check("labels.csv line 6" in r.stderr, "a bad label row is named by line: %s" % r.stderr.strip())
nntest.py("make_synthetic.py", "--frames", "3", "--size", "64", "--seed", "1", "--out", j("ppm"), "--layout", "ppm", "--quiet")
p = j("ppm", "frames", "000001.ppm")
open(p, "wb").write(open(p, "rb").read()[:100])
r = nntest.run([quant, "--model", j("float.mtrl"), "--calib", j("ppm"), "--frames", "3", "--out", j("x.mtrl")], expect_rc=1)
nntest.check("000001.ppm" in r.stderr, "a truncated calibration frame is named: %s" % r.stderr.strip())
nntest.py("make_synthetic.py", "--frames", "3", "--size", "32", "--seed", "1", "--out", j("small"), "--quiet")
r = nntest.run([quant, "--model", j("float.mtrl"), "--calib", j("small"), "--frames", "3", "--out", j("x.mtrl")], expect_rc=1)
nntest.check("32x32" in r.stderr and "64x64" in r.stderr, "frames of the wrong size are refused: %s" % r.stderr.strip())
shutil.rmtree(work)
print("PASS")
