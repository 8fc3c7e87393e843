#!/usr/bin/python3
"""canopy run --board matekf405: the F405 image in qemu-system-arm -M netduinoplus2 (-icount
shift=3), flown in lockstep with canopy-sim through canopy-hil and the HIL link.

  hover    the short F405 hover mission must be flown (took off, held, landed), and the board's
           own summary must be in the launcher's: its scheduler's tasks (the rate loop ran once
           per step, its late starts counted) and its deadline counters. Exit 77 (skip) naming
           what is missing when qemu-system-arm or the image is absent.
  missing  with no qemu-system-arm on $PATH, and with $CANOPY_F405_IMAGE naming no file,
           canopy run --board matekf405 refuses with exit 2 and names what is missing."""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

MIN_HOVER_ALTITUDE_M = 0.7   # the mission takes off to 1 m
RUN_TIMEOUT_S = 280

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--canopy", required=True)
ap.add_argument("--image", required=True)
ap.add_argument("--mission", required=True)
ap.add_argument("check", choices=["hover", "missing"])
a = ap.parse_args()


def run(env, json_path):
    return subprocess.run([a.canopy, "run", "--board", "matekf405", "--script", a.mission,
                           "--json", json_path, "--mavlink", "off", "--quiet"],
                          env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)


def fail(msg):
    print(msg)
    sys.exit(1)


with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "run.json")
    if a.check == "missing":
        r = run(dict(os.environ, PATH=tmp), out)   # an empty folder: no qemu-system-arm
        if r.returncode != 2 or "qemu-system-arm" not in r.stderr:
            fail("no qemu: expected exit 2 naming qemu-system-arm, got %d: %s" % (r.returncode, r.stderr))
        if shutil.which("qemu-system-arm") is not None:
            r = run(dict(os.environ, CANOPY_F405_IMAGE=os.path.join(tmp, "no-such.elf")), out)
            if r.returncode != 2 or "CANOPY_F405_IMAGE" not in r.stderr:
                fail("no image: expected exit 2 naming $CANOPY_F405_IMAGE, got %d: %s" % (r.returncode, r.stderr))
        print("refusals ok")
        sys.exit(0)
    if shutil.which("qemu-system-arm") is None:
        print("SKIP: qemu-system-arm not found (Debian package qemu-system-arm)")
        sys.exit(77)
    if not os.path.isfile(a.image):
        print("SKIP: %s not built (cmake --preset matekf405 && cmake --build --preset matekf405 "
              "--target canopy_matekf405)" % a.image)
        sys.exit(77)
    r = run(dict(os.environ, CANOPY_F405_IMAGE=a.image), out)
    print(r.stderr[-2000:])
    if r.returncode != 0:
        fail("canopy run --board matekf405 exited %d" % r.returncode)
    j = json.load(open(out))
    fw = j["firmware"]
    print("max altitude %.2f m, airborne %.1f s, real-time factor %.3f, on ground at end: %s"
          % (j["max_altitude_m"], j["airborne_time_s"], j["real_time_factor"], j["final_on_ground"]))
    if not (j["ok"] and j["mission"]["ok"] and j["max_altitude_m"] >= MIN_HOVER_ALTITUDE_M
            and j["final_on_ground"] and not j["collisions"]):
        fail("the hover was not flown")
    rate = fw.get("tasks", {}).get("rate")
    if rate is None or "deadline" not in fw or "rate_loop" not in fw:
        fail("the board's summary (tasks, deadline) is missing from the launcher's: %s" % sorted(fw))
    # One rate-loop run per lockstep step; the board's steps are the simulator's (a few RawIMU
    # frames before the simulator starts counting its lockstep may add some).
    if rate["runs"] != fw["steps"] or abs(fw["steps"] - j["lockstep"]["commands"]) > max(10, fw["steps"] // 1000):
        fail("rate loop ran %d times in %d board steps, simulator counted %d commands"
             % (rate["runs"], fw["steps"], j["lockstep"]["commands"]))
    if rate["max_us"] <= 0:
        fail("the board measured no rate-loop time (its SysTick clock is not the measurement clock)")
    print("board: %d steps, rate loop late %d (max step lateness %d us), rate max %d us"
          % (fw["steps"], fw["rate_loop"]["late"], fw["deadline"]["max_late_us"], rate["max_us"]))
    sys.exit(0)
