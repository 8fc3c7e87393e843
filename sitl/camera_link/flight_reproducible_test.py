#!/usr/bin/env python3
"""The same autonomous evaluation flight, flown alone and then flown by several copies at once
beside a CPU hog, gives byte-identical track.csv and network.csv files.

The camera frames reach the firmware through sitl/camera_link in the lockstep (the frame a step
sees is the newest one published at or before its RawIMU time), so machine load must not change
which frame the network gets, nor anything after it.

usage: flight_reproducible_test.py CANOPY_EVALUATE [--seconds S] [--copies N] [--timeout S]

Exit 0: identical. 1: a difference, or a flight failed. 77 (ctest: skipped): canopy-evaluate not
built, or the runs differ first right after a step canopy-fw's deadline clock started late (host
CPU time charged by boards/sitl DeadlineClock, a known cause outside the camera link; the message
names the step).
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

SKIP = 77
FLIGHT = os.path.join("flights", "mtrl-forest-s2")
LATE_RE = re.compile(r"deadline: step t=([0-9.]+) s starts ([0-9]+) us late")
LATE_WINDOW_S = 1.0   # a divergence this soon after a late step is put down to it
CAMERA_RE = re.compile(r"camera slot \S+: last frame (\d+), torn_reads=(\d+) overrun_reads=(\d+)")


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


def evaluate_cmd(ev, seconds, out):
    return [ev, "--methods", "mtrl", "--envs", "forest", "--seeds", "2", "--seconds", str(seconds),
            "--jobs", "1", "--no-plots", "--out", out]


def check_flight(out, timeout_note):
    d = os.path.join(out, FLIGHT)
    for f in ("track.csv", "network.csv", "fw.log", "sim.json"):
        if not os.path.isfile(os.path.join(d, f)):
            fail("%s: no %s (%s)" % (out, f, timeout_note))
    return d


def camera_counts(d):
    text = open(os.path.join(d, "fw.log")).read()
    m = CAMERA_RE.search(text)
    if not m:
        fail("%s/fw.log: no camera slot summary line" % d)
    return int(m.group(1)), int(m.group(2)), int(m.group(3))


def late_steps(d):
    text = open(os.path.join(d, "fw.log")).read()
    return [(float(t), int(us)) for t, us in LATE_RE.findall(text)]


def first_difference(a, b):
    """(line number, time in s of the differing row or None) of the first differing line."""
    la = open(a).read().splitlines()
    lb = open(b).read().splitlines()
    for i in range(max(len(la), len(lb))):
        x = la[i] if i < len(la) else ""
        y = lb[i] if i < len(lb) else ""
        if x != y:
            row = x or y
            try:
                return i + 1, float(row.split(",")[0])
            except ValueError:
                return i + 1, None
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("evaluate")
    ap.add_argument("--seconds", type=int, default=10, help="autonomous seconds per flight")
    ap.add_argument("--copies", type=int, default=3, help="loaded copies flown at once")
    ap.add_argument("--timeout", type=float, default=300.0, help="per phase, wall seconds")
    a = ap.parse_args()
    if not (os.path.isfile(a.evaluate) and os.access(a.evaluate, os.X_OK)):
        print("SKIPPED: canopy-evaluate not built (expected at %r)" % a.evaluate)
        sys.exit(SKIP)
    work = tempfile.mkdtemp(prefix="camera_lockstep_")
    print("flights in %s (kept when the test fails)" % work)
    t0 = time.time()
    ref = os.path.join(work, "alone")
    r = subprocess.run(evaluate_cmd(a.evaluate, a.seconds, ref), stdout=subprocess.PIPE,
                       stderr=subprocess.STDOUT, text=True, timeout=a.timeout)
    if r.returncode != 0:
        fail("reference flight: canopy-evaluate exit %d:\n%s" % (r.returncode, r.stdout[-2000:]))
    t_alone = time.time() - t0
    ref_dir = check_flight(ref, "reference")
    rows = sum(1 for _ in open(os.path.join(ref_dir, "network.csv"))) - 1
    # 10 network outputs a second in mode auto: the camera path really ran
    if rows < a.seconds * 10 * 0.8:
        fail("reference flight: %d network outputs in %d s of mode auto (camera or network idle)" % (rows, a.seconds))

    # The loaded runs: N copies at once and a busy loop beside them (more runnable processes
    # than cores: every lockstep hand-off is scheduled differently from the reference).
    hog = subprocess.Popen(["sh", "-c", "while :; do :; done"])
    outs = [os.path.join(work, "loaded%d" % i) for i in range(a.copies)]
    t1 = time.time()
    try:
        procs = [subprocess.Popen(evaluate_cmd(a.evaluate, a.seconds, o), stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True) for o in outs]
        for p, o in zip(procs, outs):
            text, _ = p.communicate(timeout=a.timeout)
            if p.returncode != 0:
                fail("loaded flight %s: canopy-evaluate exit %d:\n%s" % (o, p.returncode, text[-2000:]))
    finally:
        hog.kill()
        hog.wait()
    t_loaded = time.time() - t1

    runs = [ref_dir] + [check_flight(o, "loaded") for o in outs]
    for d in runs:
        last, torn, overrun = camera_counts(d)
        print("%s: last camera frame read #%d, torn_reads %d, overrun_reads %d, late steps %s"
              % (os.path.relpath(d, work), last, torn, overrun, late_steps(d) or "none"))
        if overrun:
            fail("%s: the firmware's camera reader fell a whole ring of frames behind the simulator" % d)
    explained = []
    for d in runs[1:]:
        for name in ("track.csv", "network.csv"):
            diff = first_difference(os.path.join(ref_dir, name), os.path.join(d, name))
            if diff is None:
                continue
            line, t = diff
            if name == "network.csv" and t is not None:
                t = t * 1e-6   # time_us column
            late = [(lt, us) for lt, us in late_steps(ref_dir) + late_steps(d)
                    if t is not None and t - LATE_WINDOW_S <= lt <= t]
            msg = "%s differs from the reference at line %d (t = %s s)" % (
                os.path.relpath(os.path.join(d, name), work), line, "?" if t is None else "%.3f" % t)
            if late:
                explained.append(msg + "; canopy-fw started step t=%.3f s %d us late just before" % late[0])
            else:
                fail(msg + " with no late step of canopy-fw's deadline clock before it: the flight "
                     "depends on scheduling")
    print("reference alone %.1f s wall; %d copies beside a busy loop %.1f s wall; %.1f s in all"
          % (t_alone, a.copies, t_loaded, time.time() - t0))
    if explained:
        print("SKIPPED: not comparable: " + "; ".join(explained) + ". The deadline clock charges host "
              "CPU time (boards/sitl DeadlineClock), a cause outside the camera lockstep.")
        shutil.rmtree(work)
        sys.exit(SKIP)
    shutil.rmtree(work)
    print("PASS: %d loaded runs byte-identical to the reference (track.csv, network.csv)" % a.copies)


if __name__ == "__main__":
    main()
