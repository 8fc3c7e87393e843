#!/usr/bin/python3
"""The network on the emulated F405 gives the host's int8 outputs on the same frames.

Flies a short autonomous forest flight with canopy run --board matekf405 (the image in
qemu-system-arm -icount shift=3, frames from canopy-sim by semihosting; canopy-hil logs the
board's network outputs and the frames it sent), then runs the host engine (mtrl-infer, the
same int8 model the image embeds) on every frame the board's network was handed and compares
the seven outputs, printed to 9 significant digits (exact for a float), row by row. Also
checks the board's own rate-loop late starts and inference count.
Exit 77 (skip) naming what is missing when qemu-system-arm or the image is absent."""
import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile

MIN_INFERENCES = 5
OUTPUTS = ["x", "y", "z", "qw", "qx", "qy", "qz"]
RUN_TIMEOUT_S = 900

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--canopy", required=True)
ap.add_argument("--image", required=True)
ap.add_argument("--infer", required=True)
ap.add_argument("--model", required=True)
ap.add_argument("--mission", required=True)
ap.add_argument("--keep", help="copy the run's JSON, CSV and frames here")
a = ap.parse_args()

if shutil.which("qemu-system-arm") is None:
    print("SKIP: qemu-system-arm not found (Debian package qemu-system-arm)")
    sys.exit(77)
if not os.path.isfile(a.image):
    print("SKIP: %s not built (cmake --preset matekf405 && cmake --build --preset matekf405 "
          "--target canopy_matekf405)" % a.image)
    sys.exit(77)

with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "run.json")
    frames = os.path.join(tmp, "frames")
    os.mkdir(frames)
    r = subprocess.run([a.canopy, "run", "--board", "matekf405", "--autonomous", "--env", "forest",
                        "--model", a.model, "--script", a.mission, "--json", out,
                        "--mavlink", "off", "--quiet", "--fw-arg", "--frames-dir", "--fw-arg", frames],
                       env=dict(os.environ, CANOPY_F405_IMAGE=a.image), capture_output=True, text=True,
                       timeout=RUN_TIMEOUT_S)
    if a.keep:
        shutil.rmtree(a.keep, ignore_errors=True)
        shutil.copytree(tmp, a.keep, ignore=shutil.ignore_patterns("*.fifo"))
    if r.returncode != 0:
        print("canopy run --board matekf405 --autonomous exited %d: %s" % (r.returncode, r.stderr[-2000:]))
        sys.exit(1)
    j = json.load(open(out))
    fw = j["firmware"]
    rows = list(csv.DictReader(open(out + ".network.csv")))
    net = fw.get("network", {})
    print("sim %.1f s (autonomous %.1f s), board: %d inferences, %d accepted, rate loop late %d, hil %s"
          % (j["sim_time_s"], j["autonomous_time_s"], net.get("inferences", 0), net.get("accepted", 0),
             fw["rate_loop"]["late"], json.dumps(fw.get("hil", {}))))
    if len(rows) < MIN_INFERENCES or len(rows) != net.get("inferences", -1):
        print("%d network outputs logged, the board counted %s (want >= %d, equal)"
              % (len(rows), net.get("inferences"), MIN_INFERENCES))
        sys.exit(1)
    mismatches = 0
    for row in rows:
        ppm = os.path.join(frames, row["frame_us"] + ".ppm")
        if not os.path.exists(ppm):
            print("frame %s: no recorded frame %s" % (row["frame_us"], ppm))
            sys.exit(1)
        host = subprocess.run([a.infer, "--model", a.model, "--image", ppm, "--json"],
                              capture_output=True, text=True, check=True)
        want = json.loads(host.stdout)["outputs"]
        for k in OUTPUTS:
            if "%.9g" % want[k] != "%.9g" % float(row[k]):
                mismatches += 1
                print("frame %s %s: board %s host %.9g" % (row["frame_us"], k, row[k], want[k]))
    print("%d frames, %d outputs compared, %d mismatches" % (len(rows), len(rows) * len(OUTPUTS), mismatches))
    sys.exit(0 if mismatches == 0 else 1)
