#!/usr/bin/python3
"""int8 vs float on held-out frames, worst frame included (issue 4; docs/nn.md, Quantisation).

Trains a small f405 model for one epoch on synthetic frames, quantises it twice with
mtrl-quantize -- the defaults (GPTQ rounding, range equalisation, min/max over every training
frame) and the plain DESIGN §7 recipe (--rounding nearest --equalize 0 --headroom 1, bias
correction on) -- and compares both with the float model on held-out frames of another seed.
Asserted, per output, as % of the float output's range over the held-out frames:
  defaults: max <= MAX_BUDGET, p99 <= P99_BUDGET, mean <= MEAN_BUDGET;
  defaults vs plain: max and mean error lower.
Prints every figure. The budgets are what this one-epoch model meets (last run: defaults max
0.78-1.81 %, p99 0.73-1.30 %, mean 0.21-0.38 %; plain max 1.16-2.29 %, mean 0.31-0.52 %), not
the issue's 1 %: that is met by the trained synthetic model (docs/nn.md: worst of 2,000 held-out
frames <= 0.99 % on all seven outputs), whose training takes far longer than a test may. Exits 77 (skipped) naming python3-torch / python3-numpy when missing.

usage: int8_accuracy_check.py MTRL_QUANTIZE MTRL_COMPARE [MTRL_DESCRIBE]
"""
import json
import os
import shutil
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "nn_train"))
import nntest  # noqa: E402

nntest.need_torch()

MAX_BUDGET = 2.5   # % of range, worst held-out frame (the 1 % holds for the trained model)
P99_BUDGET = 1.6
MEAN_BUDGET = 0.5
QUICK = os.environ.get("NN_TRAIN_QUICK", "0") == "1"  # Debug/ASan: run the steps, assert nothing
N_TRAIN, N_HELD = (40, 20) if QUICK else (1600, 400)

quant, compare = (sys.argv[1:3] + ["", ""])[:2]
nntest.need_tool(quant, "mtrl-quantize")
nntest.need_tool(compare, "mtrl-compare")
describe = sys.argv[3] if len(sys.argv) > 3 else None

work = nntest.workdir("int8acc")
j = lambda *p: os.path.join(work, *p)  # noqa: E731
for name, frames, seed in (("train", N_TRAIN, 41), ("held", N_HELD, 43)):
    nntest.py("make_synthetic.py", "--frames", str(frames), "--size", "64", "--seed", str(seed), "--out", j(name), "--quiet")
args = ["--data", j("train"), "--run", j("run"), "--preset", "f405", "--epochs", "1", "--threads", "2",
        "--export", j("float.mtrl")]
if describe:
    args += ["--describe", describe]
nntest.py(*(["train.py"] + args), timeout=600)


def quantise_and_compare(tag, extra):
    nntest.run([quant, "--model", j("float.mtrl"), "--calib", j("train"), "--frames", str(N_TRAIN),
                "--out", j(tag + ".mtrl"), "--quiet"] + extra, timeout=600)
    r = nntest.run([compare, "--float", j("float.mtrl"), "--int8", j(tag + ".mtrl"), "--data", j("held"), "--json"],
                   timeout=600)
    res = json.loads(r.stdout)["outputs"]
    print("%s: %d held-out frames, |int8 - float| in %% of range" % (tag, N_HELD))
    print("  out      max %    p99 %   mean %")
    for name, o in res.items():
        print("  %-3s %8.3f %8.3f %8.3f" % (name, o["max_err_percent_of_range"], o["p99_err_percent_of_range"],
                                          o["mean_err_percent_of_range"]))
    return res


new = quantise_and_compare("defaults", [])
old = quantise_and_compare("plain", ["--rounding", "nearest", "--equalize", "0", "--headroom", "1"])
if QUICK:
    print("note: quick mode (Debug/ASan): figures on %d frames not asserted" % N_HELD)
else:
    for name, o in new.items():
        nntest.check(o["max_err_percent_of_range"] <= MAX_BUDGET,
                     "%s: worst held-out frame %.3f %% of range <= %g %%" % (name, o["max_err_percent_of_range"], MAX_BUDGET))
        nntest.check(o["p99_err_percent_of_range"] <= P99_BUDGET,
                     "%s: p99 %.3f %% <= %g %%" % (name, o["p99_err_percent_of_range"], P99_BUDGET))
        nntest.check(o["mean_err_percent_of_range"] <= MEAN_BUDGET,
                     "%s: mean %.3f %% <= %g %%" % (name, o["mean_err_percent_of_range"], MEAN_BUDGET))
        nntest.check(o["max_err_percent_of_range"] < old[name]["max_err_percent_of_range"],
                     "%s: worst frame %.3f %% below the plain recipe's %.3f %%" % (
                         name, o["max_err_percent_of_range"], old[name]["max_err_percent_of_range"]))
        nntest.check(o["mean_err_percent_of_range"] < old[name]["mean_err_percent_of_range"],
                     "%s: mean error %.3f %% below the plain recipe's %.3f %%" % (
                         name, o["mean_err_percent_of_range"], old[name]["mean_err_percent_of_range"]))
shutil.rmtree(work)
print("PASS")
