"""The board-vs-host network check f405_network_match.py and aarch64_network_match.py share.

run() flies a short autonomous forest flight with canopy run --board BOARD --autonomous (the
board's network outputs in OUT.network.csv, every frame it was handed in --frames-dir), then
runs the host engine (mtrl-infer, the same int8 model file) on each of those frames and compares
the seven outputs, printed to 9 significant digits on both sides (exact for a float: equal text
is equal bits), row by row. Exit 0 when every output matches, 1 otherwise, 77 (skip) naming what
is missing when the emulator or the board image is absent. Flags: --canopy --image --infer
--model --mission [--keep DIR]."""
import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile

OUTPUTS = ["x", "y", "z", "qw", "qx", "qy", "qz"]


def run(doc, board, emulator, emulator_package, image_ready, build_target, image_env, min_rows,
        timeout_s, run_args=(), names=("board", "host"), check_run=None):
    """board: --board value; emulator: the program the launcher needs (skip without it);
    image_ready(path): whether --image is built (skip otherwise, naming build_target);
    image_env: the variable that hands the launcher --image; min_rows: outputs wanted at least;
    run_args: more canopy run flags; names: the two sides in mismatch lines; check_run(json,
    rows): more checks on the run, prints and returns False on a failure."""
    ap = argparse.ArgumentParser(description=doc)
    ap.add_argument("--canopy", required=True)
    ap.add_argument("--image", required=True)
    ap.add_argument("--infer", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--mission", required=True)
    ap.add_argument("--keep", help="copy the run's JSON, CSV and frames here")
    a = ap.parse_args()

    if shutil.which(emulator) is None:
        print("SKIP: %s not found (Debian package %s)" % (emulator, emulator_package))
        sys.exit(77)
    if not image_ready(a.image):
        print("SKIP: %s not built (cmake --preset %s && cmake --build --preset %s --target %s)"
              % (a.image, board, board, build_target))
        sys.exit(77)

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run.json")
        frames = os.path.join(tmp, "frames")
        os.mkdir(frames)
        r = subprocess.run([a.canopy, "run", "--board", board, "--autonomous", "--env", "forest",
                            "--model", a.model, "--script", a.mission, "--json", out] + list(run_args) +
                           ["--mavlink", "off", "--quiet", "--fw-arg", "--frames-dir", "--fw-arg", frames],
                           env=dict(os.environ, **{image_env: a.image}), capture_output=True, text=True,
                           timeout=timeout_s)
        if a.keep:
            shutil.rmtree(a.keep, ignore_errors=True)
            shutil.copytree(tmp, a.keep, ignore=shutil.ignore_patterns("*.fifo"))
        if r.returncode != 0:
            print("canopy run --board %s --autonomous exited %d: %s" % (board, r.returncode, r.stderr[-2000:]))
            sys.exit(1)
        rows = list(csv.DictReader(open(out + ".network.csv")))
        if len(rows) < min_rows:
            print("only %d network outputs on %s (want >= %d)" % (len(rows), names[0], min_rows))
            sys.exit(1)
        if check_run is not None and not check_run(json.load(open(out)), rows):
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
                    print("frame %s %s: %s %s %s %.9g" % (row["frame_us"], k, names[0], row[k], names[1], want[k]))
        print("%d frames, %d outputs compared, %d mismatches" % (len(rows), len(rows) * len(OUTPUTS), mismatches))
        sys.exit(0 if mismatches == 0 else 1)
