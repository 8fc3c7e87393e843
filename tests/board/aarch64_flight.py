#!/usr/bin/python3
"""canopy run --board linux-aarch64: the aarch64 image (canopy-linux) flown against canopy-sim
under qemu-aarch64-static on the local bus.

  hover    the short board hover mission must be flown (took off, held, landed), with --ulog:
           canopy-linux's flight log must read (canopy-log info) as the aarch64 board's, with
           attitude, rates and motors logged at their profile rates over the flight. Exit 77
           (skip) naming what is missing when qemu-aarch64-static or the aarch64 image is absent.
  missing  with no qemu-aarch64-static on $PATH, and with $CANOPY_LINUX naming no executable,
           canopy run --board refuses with exit 2 and names what is missing.
  process  canopy-linux itself: --version answers as every Canopy tool does (exit 0, the same
           version as canopy's), and a run on --bus local:NAME that ends (--duration) leaves no
           /dev/shm file behind."""
import argparse
import json
import re
import os
import shutil
import subprocess
import sys
import tempfile

MIN_HOVER_ALTITUDE_M = 1.0   # the mission takes off to 1.5 m
# Topics the default profile logs at 250 Hz (firmware/ulog kDefaultProfile), within 2 % (rates
# in the log's own time: the firmware follows the simulator's IMU timestamps).
LOGGED_250HZ = ("vehicle_attitude", "vehicle_angular_velocity", "vehicle_rates_setpoint", "actuator_motors")
MIN_RATE_HZ = 250.0 * 0.98
SYSROOT = "/usr/aarch64-linux-gnu"   # sitl/launcher's kAarch64Sysroot
RUN_S = "0.5"                        # --duration of the process check

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--canopy", required=True)
ap.add_argument("--image", required=True)
ap.add_argument("--mission", required=True)
ap.add_argument("check", choices=["hover", "missing", "process"])
a = ap.parse_args()


def run(env, json_path, ulog=None):
    extra = ["--ulog", ulog] if ulog else []
    return subprocess.run([a.canopy, "run", "--board", "linux-aarch64", "--script", a.mission,
                           "--json", json_path, "--speed", "realtime", "--mavlink", "off", "--quiet"] + extra,
                          env=env, capture_output=True, text=True, timeout=120)


def check_ulog(path):
    """canopy-log info on canopy-linux's log: the board's INFO, the 250 Hz topics at their rate."""
    tool = os.path.join(os.path.dirname(a.canopy), "canopy-log")
    r = subprocess.run([tool, "info", path], capture_output=True, text=True, timeout=60)
    if r.returncode != 0:
        print("canopy-log info %s failed: %s" % (path, r.stderr))
        return False
    if "ver_hw=linux-aarch64" not in r.stdout:
        print("the log does not name the board (ver_hw=linux-aarch64):\n" + r.stdout[:1500])
        return False
    for topic in LOGGED_250HZ:
        m = re.search(r"^  %s\s+(\d+)\s+([0-9.]+)" % topic, r.stdout, re.M)
        if not m or float(m.group(2)) < MIN_RATE_HZ:
            print("topic %s: %s (want >= %.0f Hz)" % (topic, m.group(0) if m else "missing", MIN_RATE_HZ))
            return False
    print(r.stdout.split("parameters:")[0][-1200:])
    return True


def check_process(tmp):
    """--version like the other tools; a local bus run that ends removes its bus file."""
    qemu = ["qemu-aarch64-static", "-L", SYSROOT, a.image]
    v = subprocess.run(qemu + ["--version"], capture_output=True, text=True, timeout=60)
    host = subprocess.run([a.canopy, "--version"], capture_output=True, text=True, timeout=60)
    want = "canopy-linux (Canopy) " + host.stdout.split()[-1]
    if v.returncode != 0 or v.stdout.strip() != want:
        print("--version: exit %d, %r (want exit 0, %r)" % (v.returncode, v.stdout + v.stderr, want))
        return False
    name = "aarch64proc%d" % os.getpid()
    shm = "/dev/shm/canopy-bus-" + name
    r = subprocess.run(qemu + ["--bus", "local:" + name, "--params", os.path.join(tmp, "params.bin"),
                               "--duration", RUN_S, "--console", "none"], capture_output=True, text=True, timeout=60)
    left = os.path.exists(shm)
    if left:
        os.unlink(shm)
    if r.returncode != 0 or left:
        print("--bus local:%s --duration %s: exit %d, bus file %s: %s"
              % (name, RUN_S, r.returncode, "left behind" if left else "removed", r.stdout[-800:] + r.stderr[-800:]))
        return False
    print("%s; a %s s run on local:%s exited 0 and removed its bus file" % (v.stdout.strip(), RUN_S, name))
    return True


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
    if a.check == "process":
        sys.exit(0 if check_process(tmp) else 1)
    ulg = os.path.join(tmp, "aarch64.ulg")
    r = run(dict(os.environ, CANOPY_LINUX=a.image), out, ulg)
    print(r.stderr[-2000:])
    if r.returncode != 0:
        print("canopy run --board linux-aarch64 exited %d" % r.returncode)
        sys.exit(1)
    j = json.load(open(out))
    ok = (j["ok"] and j["mission"]["ok"] and j["max_altitude_m"] >= MIN_HOVER_ALTITUDE_M
          and j["final_on_ground"] and not j["collisions"])
    print("max altitude %.2f m, airborne %.1f s, real-time factor %.2f, on ground at end: %s"
          % (j["max_altitude_m"], j["airborne_time_s"], j["real_time_factor"], j["final_on_ground"]))
    if ok and not check_ulog(ulg):
        sys.exit(1)
    sys.exit(0 if ok else 1)
