#!/usr/bin/python3
"""The autonomy data pipeline end to end, CI-sized: canopy-collect flies the expert pilot for one
simulated minute in a forest, train.py trains one epoch (heading-frame labels, picked because
the collected data has yaw_deg), export, mtrl-quantize (calibrating on the collected frames),
mtrl-infer on a collected frame. With CANOPY (the launcher; canopy-sim and canopy-fw found by
it) whose --help offers --autonomous, the int8 model then flies 60 s in autonomous mode
(tests/integration/missions/auto_forest.mission) and the vehicle must have moved; without it
that step is skipped with a message. In sanitized builds (NN_TRAIN_SANITIZED=1, set by
tests/nn_train/CMakeLists.txt when CANOPY_SANITIZE is on, as in the sitl-asan preset) the
renderer and firmware run several times slower: the flight then holds auto for 15 s (the same
mission with a shorter hold) and the distance it must cover scales with the time. Then one
DAgger round (docs/training.md §3), when canopy-evaluate sits next to the launcher: an
evaluation flight of the same length, `canopy-collect --relabel` of its poses, and one epoch
of train.py on both sets from the first model (--init).
Asserts the pipeline runs, not the metrics.
usage: test_pipeline_ci.py CANOPY_COLLECT MTRL_QUANTIZE MTRL_INFER [CANOPY]
"""

import json
import math
import os
import shutil
import subprocess
import sys
import time

import nntest

nntest.need_torch()
import numpy as np  # noqa: E402
import dataset as ds  # noqa: E402

collect, quantize, infer = (sys.argv[i] if len(sys.argv) > i else "" for i in (1, 2, 3))
canopy = sys.argv[4] if len(sys.argv) > 4 else ""
nntest.need_tool(collect, "canopy-collect")
nntest.need_tool(quantize, "mtrl-quantize")
nntest.need_tool(infer, "mtrl-infer")
MISSION = os.path.join(nntest.REPO, "tests", "integration", "missions", "auto_forest.mission")
SANITIZED = os.environ.get("NN_TRAIN_SANITIZED", "0") == "1"
FULL_FLIGHT_S = 60        # the mission's hold in autonomous mode
FLIGHT_S = 15 if SANITIZED else FULL_FLIGHT_S
MOVED_PER_FULL_M = 1.0    # the vehicle must get this far from where autonomous mode began in 60 s
MOVED_M = MOVED_PER_FULL_M * FLIGHT_S / FULL_FLIGHT_S
# Sanitized tools are several times slower, and ctest -j2 runs this beside other heavy tests: a
# 1-minute collection took over 120 s in sitl-asan. Every step's timeout is scaled by this.
SLOW = 5 if SANITIZED else 1

t0 = time.time()
work = nntest.workdir("pipeline")
data = os.path.join(work, "forest1")
nntest.run([collect, "--env", "forest", "--seed", "3", "--minutes", "1", "--size", "64x64", "--quiet", "--out", data],
           timeout=120 * SLOW)
d = ds.Dataset(data)
nntest.check(len(d) >= 1000 and "yaw_deg" in d.columns, "collected %d labelled frames with yaw_deg" % len(d))

run = os.path.join(work, "run")
flt = os.path.join(work, "float.mtrl")
r = nntest.py("train.py", "--data", data, "--run", run, "--epochs", "1", "--threads", "1", "--batch", "16",
              "--export", flt, timeout=300 * SLOW)
nntest.check("labels: heading frame" in r.stdout, "train.py trains on heading-frame labels")
hist = json.load(open(os.path.join(run, "history.json")))
ep = hist["epochs"][0]
nntest.check(len(hist["epochs"]) == 1 and math.isfinite(ep["val_loss"]),
             "one epoch: train loss %.5f, validation loss %.5f (before %.5f)" % (ep["train_loss_last_pass"], ep["val_loss"], hist["initial_val_loss"]))

i8 = os.path.join(work, "int8.mtrl")
nntest.run([quantize, "--model", flt, "--calib", data, "--frames", "200", "--out", i8, "--quiet"], timeout=300 * SLOW)
nntest.check(os.path.getsize(i8) < os.path.getsize(flt), "quantised: %d bytes (float %d)" % (os.path.getsize(i8), os.path.getsize(flt)))
ppm = os.path.join(work, "frame.ppm")
ds.write_ppm(ppm, d.image(len(d) // 2))
out = json.loads(nntest.run([infer, "--model", i8, "--image", ppm, "--json"]).stdout)["outputs"]
vals = [out[k] for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]
qn = math.sqrt(sum(v * v for v in vals[3:]))
nntest.check(all(math.isfinite(v) for v in vals) and abs(qn - 1) < 0.05 and abs(vals[0]) < 1.0,
             "int8 inference on a collected frame: %s (|q| %.3f)" % (" ".join("%.4f" % v for v in vals), qn))
print("pipeline without flight: %.1f s" % (time.time() - t0), flush=True)

# ---- 60 s autonomous flight (15 s sanitized), when the launcher can do it --------------------
if not canopy or not os.access(canopy, os.X_OK):
    print("flight step SKIPPED: canopy launcher not built (argument %r)" % canopy)
else:
    h = subprocess.run([canopy, "--help"], capture_output=True, text=True, timeout=30)
    if "--autonomous" not in h.stdout + h.stderr:
        print("flight step SKIPPED: %s --help offers no --autonomous" % canopy)
    else:
        mission_file = MISSION
        if FLIGHT_S != FULL_FLIGHT_S:
            lines = open(MISSION).read().splitlines()
            hold = "hold %d" % FULL_FLIGHT_S
            if lines.count(hold) != 1:
                nntest.fail("%s has no single line %r to shorten" % (MISSION, hold))
            mission_file = os.path.join(work, "auto_forest_%ds.mission" % FLIGHT_S)
            with open(mission_file, "w") as f:
                f.write("\n".join("hold %d" % FLIGHT_S if ln == hold else ln for ln in lines) + "\n")
        print("flight step: %d s in autonomous mode (%s), moved threshold %.2f m" %
              (FLIGHT_S, "sanitized build: NN_TRAIN_SANITIZED=1, renderer and firmware are slow" if SANITIZED
               else "plain build", MOVED_M), flush=True)
        summary = os.path.join(work, "flight.json")
        csv_path = os.path.join(work, "flight.csv")
        # A one-epoch model may hit a trunk: canopy run then exits 3 with the collision as its
        # reason (docs/reliability.md). That is a verdict on the model, not on the pipeline, so
        # exit 3 is accepted when the reason is a collision; any other failure is not.
        r = nntest.run([canopy, "run", "--autonomous", "--env", "forest", "--model", i8, "--script", mission_file,
                        "--json", summary, "--csv", csv_path, "--quiet"], expect_rc=None, timeout=600 * SLOW)
        s = json.load(open(summary))
        mission = s.get("mission") or next((v["mission"] for v in s.values() if isinstance(v, dict) and "mission" in v), None)
        reason = str((mission or {}).get("reason", ""))
        if r.returncode != 0 and not (r.returncode == 3 and reason.startswith("collision")):
            print(r.stdout)
            print(r.stderr)
            nntest.fail("canopy run exited %d (%s)" % (r.returncode, reason))
        if r.returncode == 3:
            print("note: the one-epoch model collided (%s); the pipeline check goes on" % reason)
        nntest.check(mission is not None and mission.get("done") and all(st.get("completed") for st in mission.get("steps", [])),
                     "the mission (take off, mode auto, hold %d) completed" % FLIGHT_S)
        rows = np.genfromtxt(csv_path, delimiter=",", names=True)
        for c in ("t_s", "n_m", "e_m"):
            if c not in rows.dtype.names:
                nntest.fail("%s has no column %s (has %s)" % (csv_path, c, ",".join(rows.dtype.names)))
        # the last FLIGHT_S of the flight are the autonomous hold: how far from where it began
        tail = rows[rows["t_s"] >= rows["t_s"][-1] - FLIGHT_S]
        moved = float(np.max(np.hypot(tail["n_m"] - tail["n_m"][0], tail["e_m"] - tail["e_m"][0])))
        nntest.check(moved >= MOVED_M, "autonomous %d s: the vehicle moved %.2f m from where auto began (>= %.2f)" % (FLIGHT_S, moved, MOVED_M))

        # ---- one DAgger round, CI-sized: evaluate flight -> relabel -> fine-tune (--init) ------
        evaluate = os.path.join(os.path.dirname(canopy), "canopy-evaluate")
        if not os.access(evaluate, os.X_OK):
            print("DAgger step SKIPPED: %s not built" % evaluate)
        else:
            ev = os.path.join(work, "eval")
            nntest.run([evaluate, "--methods", "mtrl", "--model", "mtrl=" + i8, "--envs", "forest", "--seeds", "3",
                        "--seconds", str(FLIGHT_S), "--no-plots", "--out", ev], timeout=600 * SLOW)
            dag = os.path.join(work, "dagger")
            nntest.run([collect, "--relabel", ev, "--out", dag, "--quiet"], timeout=120 * SLOW)
            dd = ds.Dataset(dag)
            # track.csv has 10 rows per second; the safety pilot's rows are left out
            nntest.check(FLIGHT_S * 10 // 2 <= len(dd) <= FLIGHT_S * 10 + 10 and "yaw_deg" in dd.columns,
                         "relabelled %d poses of the %d s evaluation flight" % (len(dd), FLIGHT_S))
            run2 = os.path.join(work, "run2")
            r = nntest.py("train.py", "--data", data, "--data", dag, "--val", data, "--run", run2, "--epochs", "1",
                          "--threads", "1", "--batch", "16", "--init", os.path.join(run, "checkpoint.pt"), timeout=300 * SLOW)
            h2 = json.load(open(os.path.join(run2, "history.json")))
            nntest.check(h2.get("init") and h2["train_frames"] == len(d) + len(dd) and math.isfinite(h2["epochs"][0]["val_loss"]),
                         "fine-tuned from the first model on %d + %d frames: validation loss %.5f" % (
                             len(d), len(dd), h2["epochs"][0]["val_loss"]))
shutil.rmtree(work)
print("total %.1f s" % (time.time() - t0))
print("PASS")
