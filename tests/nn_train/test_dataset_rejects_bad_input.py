#!/usr/bin/python3
"""Bad dataset rows and files are rejected with a message naming the file and row.

usage: test_dataset_rejects_bad_input.py [MTRL_QUANTIZE [FLOAT_MODEL_DIR_UNUSED]]
The Python reader is checked always (needs numpy); train.py when torch imports; the C++
reader inside mtrl-quantize when its path is given and built.
"""

import json
import os
import shutil
import sys

import nntest

try:
    import numpy  # noqa: F401
except ImportError as e:
    print("SKIPPED: numpy not importable (%s); install the Debian package python3-numpy" % e)
    sys.exit(nntest.SKIP)

import dataset as ds  # noqa: E402

work = nntest.workdir("bad")
SIZE = 16


_base = {}


def fresh(name, layout="ppm", labels="csv"):
    """A copy of a generated 6-frame dataset (generated once per layout/labels kind)."""
    key = (layout, labels)
    if key not in _base:
        _base[key] = os.path.join(work, "base_%s_%s" % key)
        nntest.py("make_synthetic.py", "--frames", "6", "--size", str(SIZE), "--seed", "5",
                  "--out", _base[key], "--layout", layout, "--labels", labels, "--quiet")
    d = os.path.join(work, name)
    shutil.copytree(_base[key], d)
    return d


def edit_csv(d, line_no, column, value):
    p = os.path.join(d, "labels.csv")
    lines = open(p).read().splitlines()
    header = lines[0].split(",")
    f = lines[line_no - 1].split(",")
    f[header.index(column)] = value
    lines[line_no - 1] = ",".join(f)
    open(p, "w").write("\n".join(lines) + "\n")


def expect_reject(d, *needles):
    try:
        ds.Dataset(d)
    except ds.DatasetError as e:
        msg = str(e)
        for n in needles:
            nntest.check(n in msg, "%s: message names %r (%s)" % (os.path.basename(d), n, msg.splitlines()[1].strip()))
        return msg
    nntest.fail("%s: dataset accepted, expected a rejection naming %s" % (d, needles))


# A good dataset of every layout is accepted and round-trips its labels.
for layout in ds.FRAME_KINDS:
    for labels in ("csv", "json"):
        d = fresh("good_%s_%s" % (layout, labels), layout, labels)
        x = ds.Dataset(d)
        nntest.check(len(x) == 6 and x.images(range(6)).shape == (6, SIZE, SIZE, 3), "good %s/%s dataset loads" % (layout, labels))
ref = ds.Dataset(os.path.join(work, "good_ppm_csv"))
alt = ds.Dataset(os.path.join(work, "good_packed_json"))
nntest.check(abs(ref.labels - alt.labels).max() < 1e-6 and (ref.images(range(6)) == alt.images(range(6))).all(),
             "same seed gives the same frames and labels in every layout")

d = fresh("nonnumeric"); edit_csv(d, 4, "qx", "abc")
expect_reject(d, "labels.csv line 4", "qx is 'abc'")
d = fresh("nan"); edit_csv(d, 3, "y", "nan")
expect_reject(d, "labels.csv line 3", "y is 'nan', not finite")
d = fresh("norm"); edit_csv(d, 5, "qw", "3")
expect_reject(d, "labels.csv line 5", "norm")
d = fresh("dup"); edit_csv(d, 6, "frame", "1")
expect_reject(d, "labels.csv line 6", "frame 1 repeated")
d = fresh("negframe"); edit_csv(d, 2, "frame", "-3")
expect_reject(d, "labels.csv line 2", "not a non-negative integer")
d = fresh("empty_value"); edit_csv(d, 2, "z", "")
expect_reject(d, "labels.csv line 2", "z missing")
d = fresh("fields")
p = os.path.join(d, "labels.csv"); lines = open(p).read().splitlines(); lines[2] += ",7"; open(p, "w").write("\n".join(lines) + "\n")
expect_reject(d, "labels.csv line 3", "fields")
d = fresh("header")
p = os.path.join(d, "labels.csv"); lines = open(p).read().splitlines(); lines[0] = lines[0].replace("qz", "qq"); open(p, "w").write("\n".join(lines) + "\n")
expect_reject(d, "labels.csv line 1", "lacks column(s) qz")
d = fresh("escape"); edit_csv(d, 2, "file", "../../etc/passwd")
expect_reject(d, "labels.csv line 2", "plain path")
d = fresh("missing_file"); os.remove(os.path.join(d, "frames", "000003.ppm"))
expect_reject(d, "000003.ppm", "file missing")
d = fresh("truncated_ppm")
p = os.path.join(d, "frames", "000002.ppm"); b = open(p, "rb").read(); open(p, "wb").write(b[:40])
expect_reject(d, "000002.ppm", "truncated")
d = fresh("magic_ppm")
p = os.path.join(d, "frames", "000001.ppm"); b = open(p, "rb").read(); open(p, "wb").write(b"P3" + b[2:])
expect_reject(d, "000001.ppm", "not a binary PPM")
d = fresh("size_ppm")
ds.write_ppm(os.path.join(d, "frames", "000004.ppm"), numpy.zeros((SIZE, SIZE + 1, 3), numpy.uint8))
expect_reject(d, "000004.ppm", "is %dx%d, manifest says %dx%d" % (SIZE + 1, SIZE, SIZE, SIZE))
d = fresh("maxval_ppm")
p = os.path.join(d, "frames", "000000.ppm"); b = open(p, "rb").read(); open(p, "wb").write(b.replace(b"255\n", b"65535\n", 1))
expect_reject(d, "000000.ppm", "maxval")
d = fresh("bgr_size", layout="bgr")
p = os.path.join(d, "frames", "000002.bgr"); open(p, "ab").write(b"\0")
expect_reject(d, "000002.bgr", "raw BGR file has %d bytes" % (SIZE * SIZE * 3 + 1))
d = fresh("packed_short", layout="packed")
p = os.path.join(d, "frames.bgr"); b = open(p, "rb").read(); open(p, "wb").write(b[:SIZE * SIZE * 3 * 4])
expect_reject(d, "label row for frame 4", "holds frames 0..3")
d = fresh("packed_odd", layout="packed")
p = os.path.join(d, "frames.bgr"); open(p, "ab").write(b"\0\0")
expect_reject(d, "frames.bgr", "not a multiple")
d = fresh("manifest_version")
p = os.path.join(d, "dataset.json"); m = json.load(open(p)); m["version"] = 7; json.dump(m, open(p, "w"))
expect_reject(d, "dataset.json", "\"version\" is 7")
d = fresh("manifest_json")
open(os.path.join(d, "dataset.json"), "w").write("{ not json")
expect_reject(d, "dataset.json", "not valid JSON")
d = fresh("manifest_missing"); os.remove(os.path.join(d, "dataset.json"))
expect_reject(d, "dataset.json", "manifest missing")
d = fresh("json_labels", labels="json")
p = os.path.join(d, "labels.json"); rows = json.load(open(p)); rows[2]["qy"] = "x"; json.dump(rows, open(p, "w"))
expect_reject(d, "labels.json row 2", "qy is 'x'")
d = fresh("many")
for line in range(2, 8):
    edit_csv(d, line, "x", "bad")
msg = expect_reject(d, "line 2", "line 7")
nntest.check(msg.count("not a number") == 6, "every bad row is listed, not only the first")

# The command-line checker exits non-zero with the same message.
r = nntest.py("dataset.py", "check", os.path.join(work, "nonnumeric"), expect_rc=1)
nntest.check("line 4: qx is 'abc'" in r.stderr, "dataset.py check prints the bad row and exits 1")
r = nntest.py("dataset.py", "check", os.path.join(work, "good_ppm_csv"))
nntest.check("6 frames" in r.stdout, "dataset.py check accepts a good dataset")

# The trainer refuses a bad dataset before training.
try:
    import torch  # noqa: F401
    r = nntest.py("train.py", "--data", os.path.join(work, "truncated_ppm"), "--run", os.path.join(work, "run"),
                  "--preset", "f405", expect_rc=1)
    nntest.check("000002.ppm" in r.stderr and "truncated" in r.stderr, "train.py rejects a bad dataset naming the file")
    r = nntest.py("train.py", "--data", os.path.join(work, "good_ppm_csv"), "--run", os.path.join(work, "run"),
                  "--preset", "f405", expect_rc=1)
    nntest.check("16x16 frames; preset f405 takes 64x64" in r.stderr, "train.py rejects frames of the wrong size")
except ImportError:
    print("note: python3-torch not importable; train.py checks skipped")

# The C++ reader behind mtrl-quantize rejects bad calibration sets too.
tool = sys.argv[1] if len(sys.argv) > 1 else ""
if tool and os.path.isfile(tool):
    fake_model = os.path.join(work, "none.mtrl")
    r = nntest.run([tool, "--model", fake_model, "--calib", work, "--frames", "1", "--out", os.path.join(work, "o.mtrl")], expect_rc=1)
    nntest.check("none.mtrl" in r.stderr, "mtrl-quantize names a missing model file")
    r = nntest.run([tool, "--model", fake_model, "--calib", work, "--frames", "0", "--out", "x"], expect_rc=2)
    nntest.check("--frames '0'" in r.stderr, "mtrl-quantize rejects --frames 0")
    r = nntest.run([tool, "--model", fake_model, "--calib", work, "--frames", "1", "--percentile", "100", "--out", "x"], expect_rc=2)
    nntest.check("--percentile '100'" in r.stderr, "mtrl-quantize rejects --percentile 100")
else:
    print("note: mtrl-quantize not given; C++ reader checks run in test_int8_matches_float")

shutil.rmtree(work)
print("PASS")
