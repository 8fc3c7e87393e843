#!/usr/bin/python3
"""canopy run --board linux-aarch64: the aarch64 image (canopy-linux) flown against canopy-sim
under qemu-aarch64-static on the local bus.

  hover    the short board hover mission must be flown (took off, held, landed). Exit 77 (skip)
           naming what is missing when qemu-aarch64-static or the aarch64 image is absent.
  missing  with no qemu-aarch64-static on $PATH, and with $CANOPY_LINUX naming no executable,
           canopy run --board refuses with exit 2 and names what is missing."""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

MIN_HOVER_ALTITUDE_M = 1.0   # the mission takes off to 1.5 m

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--canopy", required=True)
ap.add_argument("--image", required=True)
ap.add_argument("--mission", required=True)
ap.add_argument("check", choices=["hover", "missing"])
a = ap.parse_args()


def run(env, json_path):
    return subprocess.run([a.canopy, "run", "--board", "linux-aarch64", "--script", a.mission,
                           "--json", json_path, "--speed", "realtime", "--mavlink", "off", "--quiet"],
                          env=env, capture_output=True, text=True, timeout=120)


with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "run.json")
    if a.check == "missing":
        env = dict(os.environ, PATH=tmp)   # an empty folder: no qemu-aarch64-static
        r = run(env, out)
        if r.returncode != 2 or "qemu-aarch64-static" not in r.stderr:
            print("no qemu: expected exit 2 naming qemu-aarch64-static, got %d: %s" % (r.returncode, r.stderr))
            sys.exit(1)
        if shutil.which("qemu-aarch64-static") is not None:
            env = dict(os.environ, CANOPY_LINUX=os.path.join(tmp, "no-such-image"))
            r = run(env, out)
            if r.returncode != 2 or "CANOPY_LINUX" not in r.stderr:
                print("no image: expected exit 2 naming $CANOPY_LINUX, got %d: %s" % (r.returncode, r.stderr))
                sys.exit(1)
        print("refusals ok")
        sys.exit(0)
    if shutil.which("qemu-aarch64-static") is None:
        print("SKIP: qemu-aarch64-static not found (Debian package qemu-user-static)")
        sys.exit(77)
    if not os.access(a.image, os.X_OK):
        print("SKIP: %s not built (cmake --preset linux-aarch64 && cmake --build --preset linux-aarch64 "
              "--target canopy-linux)" % a.image)
        sys.exit(77)
    r = run(dict(os.environ, CANOPY_LINUX=a.image), out)
    print(r.stderr[-2000:])
    if r.returncode != 0:
        print("canopy run --board linux-aarch64 exited %d" % r.returncode)
        sys.exit(1)
    j = json.load(open(out))
    ok = (j["ok"] and j["mission"]["ok"] and j["max_altitude_m"] >= MIN_HOVER_ALTITUDE_M
          and j["final_on_ground"] and not j["collisions"])
    print("max altitude %.2f m, airborne %.1f s, real-time factor %.2f, on ground at end: %s"
          % (j["max_altitude_m"], j["airborne_time_s"], j["real_time_factor"], j["final_on_ground"]))
    sys.exit(0 if ok else 1)
