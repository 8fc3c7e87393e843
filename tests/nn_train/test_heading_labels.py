#!/usr/bin/python3
"""Heading-frame labels (nn/train/labels.py, train.py --labels): the world offset rotated into the
heading at k (x forward, y right, z down unchanged) and q = q_yaw(k)^-1 * q(k+1) with qw >= 0.

Checked against rotation matrices built here independently of labels.py: the same motion flown
at any absolute heading gives the same heading labels; a known case by hand; the qw >= 0 sign
flip at a heading of 180 degrees does not reach the heading labels; world labels are recovered by
rotating back. train.py: --labels heading on data without yaw_deg stops naming the column; auto
picks world there and heading on data with yaw_deg; a bad yaw_deg value names the line.
usage: test_heading_labels.py
"""

import csv
import json
import math
import os
import shutil
import sys

import nntest

nntest.need_torch()
import numpy as np  # noqa: E402
import dataset as ds  # noqa: E402
import labels as lab  # noqa: E402


def rot_zyx(yaw, pitch, roll):
    """Body-to-world rotation matrix, NED/FRD, ZYX Euler angles (independent of labels.py)."""
    cy, sy, cp, sp, cr, sr = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def mat_to_quat(r):
    """Rotation matrix -> (w,x,y,z), qw >= 0 (Shepperd's method, largest diagonal branch)."""
    t = np.trace(r)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q if q[0] >= 0 else -q


def quat_to_mat(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# 1. A known case by hand: heading east (90 deg), moving 5 cm east and 1 cm north, level.
q_east = mat_to_quat(rot_zyx(math.radians(90), 0, 0))
h = lab.to_heading_frame(np.array([[0.01, 0.05, -0.002, *q_east]]), np.array([90.0]))[0]
nntest.check(abs(h[0] - 0.05) < 1e-6 and abs(h[1] + 0.01) < 1e-6 and abs(h[2] + 0.002) < 1e-7,
             "heading east, 5 cm east + 1 cm north -> x 0.05 forward, y -0.01 (left), z kept: %s" % np.round(h[:3], 6))
nntest.check(np.allclose(h[3:], [1, 0, 0, 0], atol=1e-6), "no turn, no tilt -> identity quaternion %s" % np.round(h[3:], 6))

# 2. Same motion at many absolute headings: identical heading labels, equal to the body motion.
rng = np.random.default_rng(11)
fwd, right, down = 0.043, -0.007, 0.004
turn, pitch, roll = math.radians(1.3), math.radians(-4.0), math.radians(2.5)
rows, yaws = [], []
for yaw_deg in np.concatenate([np.linspace(-179.9, 179.9, 37), rng.uniform(-180, 180, 20)]):
    psi = math.radians(yaw_deg)
    d_world = rot_zyx(psi, 0, 0) @ np.array([fwd, right, down])
    q_next = mat_to_quat(rot_zyx(psi + turn, pitch, roll))
    rows.append([*d_world, *q_next])
    yaws.append(yaw_deg)
rows, yaws = np.array(rows), np.array(yaws)
hh = lab.to_heading_frame(rows, yaws).astype(np.float64)
expect_q = mat_to_quat(rot_zyx(turn, pitch, roll))
nntest.check(np.abs(hh[:, :3] - [fwd, right, down]).max() < 1e-7,
             "offset at %d headings -> the body-frame offset (max error %.2g)" % (len(yaws), np.abs(hh[:, :3] - [fwd, right, down]).max()))
nntest.check(np.abs(hh[:, 3:] - expect_q).max() < 1e-6,
             "quaternion at every heading = turn+tilt only %s (max error %.2g)" % (np.round(expect_q, 5), np.abs(hh[:, 3:] - expect_q).max()))
# the world labels of these rows do jump (qw >= 0 flips qz near 180 deg); the heading ones do not
nntest.check(np.ptp(rows[:, 6]) > 1.5 and np.ptp(hh[:, 6]) < 1e-6,
             "world qz spans %.2f over the headings, heading qz spans %.1g" % (np.ptp(rows[:, 6]), np.ptp(hh[:, 6])))
nntest.check((hh[:, 3] >= 0).all(), "canonical qw >= 0")

# 3. Random poses: rotating back recovers the world labels (matrix check, independent).
worst = 0.0
for _ in range(200):
    psi = rng.uniform(-math.pi, math.pi)
    q_next = mat_to_quat(rot_zyx(rng.uniform(-math.pi, math.pi), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)))
    d = rng.normal(0, 0.03, 3)
    out = lab.to_heading_frame(np.array([[*d, *q_next]]), np.array([math.degrees(psi)]))[0].astype(np.float64)
    ryaw = rot_zyx(psi, 0, 0)
    worst = max(worst, np.abs(ryaw @ out[:3] - d).max(), np.abs(ryaw @ quat_to_mat(out[3:]) - quat_to_mat(q_next)).max())
nntest.check(worst < 1e-6, "200 random poses: R_yaw(k) * heading labels = world labels (max error %.2g)" % worst)

# 4. train.py: which frame, and the errors.
work = nntest.workdir("heading")
synth = os.path.join(work, "synth")
nntest.py("make_synthetic.py", "--frames", "40", "--size", "64", "--seed", "5", "--out", synth, "--quiet")
r = nntest.py("train.py", "--data", synth, "--run", os.path.join(work, "r1"), "--labels", "heading",
              "--max-frames", "16", expect_rc=1)
nntest.check("yaw_deg" in r.stderr and "--labels world" in r.stderr,
             "--labels heading without yaw_deg stops naming the column: %s" % r.stderr.strip())
r = nntest.py("train.py", "--data", synth, "--run", os.path.join(work, "r2"), "--max-frames", "16", "--max-steps", "1")
nntest.check("labels: world frame" in r.stdout, "auto picks world for data without yaw_deg")

# a copy with a yaw_deg column: auto picks heading, and the training labels are the transform's
withyaw = os.path.join(work, "withyaw")
shutil.copytree(synth, withyaw)
src = ds.Dataset(synth)
yaw_col = rng.uniform(-180, 180, len(src))
with open(os.path.join(withyaw, "labels.csv"), "w", newline="") as f:
    wr = csv.writer(f)
    wr.writerow(["frame", "x", "y", "z", "qw", "qx", "qy", "qz", "yaw_deg"])
    for k, (row, y) in enumerate(zip(src.labels, yaw_col)):
        wr.writerow([src.ids[k]] + ["%.9g" % v for v in row] + ["%.6f" % y])
loaded = ds.Dataset(withyaw)
nntest.check(np.allclose(loaded.columns["yaw_deg"], yaw_col, atol=1e-5), "dataset.py reads the yaw_deg column")
used = lab.apply("auto", loaded)
nntest.check(used == "heading" and np.allclose(loaded.labels, lab.to_heading_frame(src.labels, yaw_col), atol=1e-6),
             "auto on data with yaw_deg trains on the heading-frame labels")
r = nntest.py("train.py", "--data", withyaw, "--run", os.path.join(work, "r3"), "--max-frames", "16", "--max-steps", "1")
nntest.check("labels: heading frame" in r.stdout, "train.py reports the heading frame")
r = nntest.py("train.py", "--data", withyaw, "--run", os.path.join(work, "r3"), "--max-frames", "16", "--resume",
              "--labels", "world", expect_rc=1)
nntest.check("label_frame" in r.stderr, "--resume in another label frame is refused: %s" % r.stderr.strip())

# labels.py convert: a copy with the heading labels stored (label_frame heading, no yaw_deg)
conv = os.path.join(work, "converted")
nntest.run([sys.executable, os.path.join(nntest.TRAIN, "labels.py"), "convert", withyaw, conv])
c = ds.Dataset(conv)
nntest.check(c.manifest.get("label_frame") == "heading" and "yaw_deg" not in c.columns
             and np.allclose(c.labels, lab.to_heading_frame(src.labels, yaw_col), atol=1e-6),
             "convert stores the heading-frame labels")
nntest.check(lab.apply("auto", ds.Dataset(conv)) == "heading" and np.allclose(ds.Dataset(conv).labels, c.labels),
             "a converted dataset is not rotated a second time")
r = nntest.py("train.py", "--data", conv, "--run", os.path.join(work, "r5"), "--labels", "world", expect_rc=1)
nntest.check("already in the heading frame" in r.stderr, "--labels world on converted data refused: " + r.stderr.strip())

# a bad yaw_deg value is an error naming the line
with open(os.path.join(withyaw, "labels.csv")) as f:
    lines = f.read().splitlines()
lines[3] = lines[3].rsplit(",", 1)[0] + ",north"
with open(os.path.join(withyaw, "labels.csv"), "w") as f:
    f.write("\n".join(lines) + "\n")
r = nntest.py("train.py", "--data", withyaw, "--run", os.path.join(work, "r4"), expect_rc=1)
nntest.check("line 4" in r.stderr and "yaw_deg" in r.stderr, "bad yaw_deg names the line: %s" % r.stderr.strip())
shutil.rmtree(work)
print("PASS")
