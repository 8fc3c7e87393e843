#!/usr/bin/python3
"""The network on the aarch64 image gives bit-identical outputs to x86's on the same frames.

Flies a short autonomous forest flight with canopy run --board linux-aarch64 (canopy-linux under
qemu-aarch64-static, its --network-log CSV and --frames-dir frames), then runs the x86 engine
(mtrl-infer, optimised int8 kernels) on every frame the aarch64 network was handed and compares
the seven outputs, printed to 9 significant digits (exact for a float), row by row.
Exit 77 (skip) naming what is missing when qemu-aarch64-static or the aarch64 image is absent."""
import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile

MIN_INFERENCES = 10   # 5 s in autonomous mode at the 10 Hz network slot: ~50
OUTPUTS = ["x", "y", "z", "qw", "qx", "qy", "qz"]

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--canopy", required=True)
ap.add_argument("--image", required=True)
ap.add_argument("--infer", required=True)
ap.add_argument("--model", required=True)
ap.add_argument("--mission", required=True)
a = ap.parse_args()

if shutil.which("qemu-aarch64-static") is None:
    print("SKIP: qemu-aarch64-static not found (Debian package qemu-user-static)")
    sys.exit(77)
if not os.access(a.image, os.X_OK):
    print("SKIP: %s not built (cmake --preset linux-aarch64 && cmake --build --preset linux-aarch64 "
          "--target canopy-linux)" % a.image)
    sys.exit(77)

with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "run.json")
    frames = os.path.join(tmp, "frames")
    os.mkdir(frames)
    r = subprocess.run([a.canopy, "run", "--board", "linux-aarch64", "--autonomous", "--env", "forest",
                        "--model", a.model, "--script", a.mission, "--json", out, "--speed", "realtime",
                        "--mavlink", "off", "--quiet", "--fw-arg", "--frames-dir", "--fw-arg", frames],
                       env=dict(os.environ, CANOPY_LINUX=a.image), capture_output=True, text=True,
                       timeout=120)
    if r.returncode != 0:
        print("canopy run --board linux-aarch64 --autonomous exited %d: %s" % (r.returncode, r.stderr[-2000:]))
        sys.exit(1)
    rows = list(csv.DictReader(open(out + ".network.csv")))
    if len(rows) < MIN_INFERENCES:
        print("only %d network outputs on aarch64 (want >= %d)" % (len(rows), MIN_INFERENCES))
        sys.exit(1)
    mismatches = 0
    for row in rows:
        ppm = os.path.join(frames, row["frame_us"] + ".ppm")
        if not os.path.exists(ppm):
            print("frame %s: no recorded frame %s" % (row["frame_us"], ppm))
            sys.exit(1)
        x86 = subprocess.run([a.infer, "--model", a.model, "--image", ppm, "--json"],
                             capture_output=True, text=True, check=True)
        want = json.loads(x86.stdout)["outputs"]
        for k in OUTPUTS:
            # Both sides print a float to 9 significant digits: equal text is equal bits.
            if "%.9g" % want[k] != "%.9g" % float(row[k]):
                mismatches += 1
                print("frame %s %s: aarch64 %s x86 %.9g" % (row["frame_us"], k, row[k], want[k]))
    print("%d frames, %d outputs compared, %d mismatches" % (len(rows), len(rows) * len(OUTPUTS), mismatches))
    sys.exit(0 if mismatches == 0 else 1)
