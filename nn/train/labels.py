#!/usr/bin/python3
"""Label frames for training: the dataset's world-NED labels (docs/dataset.md) or the same
motion seen from the vehicle's heading at frame k.

A single camera image does not show the absolute heading, so a world-NED offset (north, east)
cannot be predicted from it; the heading frame removes the heading:
  x, y  = the world offset (dN, dE) rotated into the heading at k: x forward, y right;
  z     = dD unchanged (down);
  q     = q_yaw(k)^-1 * q(k+1), canonical qw >= 0: the turn over one frame plus the tilt at k+1,
          without the absolute heading (Hamilton, w x y z; q_yaw = rotation about world down).
The heading at k comes from the dataset's yaw_deg column (canopy-collect writes it).

  /usr/bin/python3 nn/train/labels.py convert SRC DST
writes a copy of dataset SRC whose labels are already in the heading frame (manifest key
"label_frame": "heading", no yaw_deg column, frames linked to SRC's), for tools that read the
labels as they are (mtrl-compare's MAE vs labels).
"""

import csv
import json
import os
import sys

import numpy as np

FRAMES = ("heading", "world")


class LabelFrameError(Exception):
    pass


def quat_yaw(yaw_rad):
    """(N,4) unit quaternions of a rotation by yaw about world down (NED)."""
    h = 0.5 * np.asarray(yaw_rad, dtype=np.float64)
    z = np.zeros_like(h)
    return np.stack([np.cos(h), z, z, np.sin(h)], axis=1)


def quat_mul(a, b):
    """Hamilton product a*b of (N,4) arrays (w, x, y, z)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)


def quat_conj(q):
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def to_heading_frame(labels, yaw_deg):
    """labels (N,7) world NED (x,y,z = dN,dE,dD; q = attitude at k+1); yaw_deg (N,) heading at k.
    Returns (N,7) float32 in the heading frame."""
    lab = np.asarray(labels, dtype=np.float64)
    yaw = np.radians(np.asarray(yaw_deg, dtype=np.float64))
    if lab.ndim != 2 or lab.shape[1] != 7 or yaw.shape != (lab.shape[0],):
        raise LabelFrameError("labels %s and yaw %s do not pair up" % (lab.shape, yaw.shape))
    c, s = np.cos(yaw), np.sin(yaw)
    dn, de, dd = lab[:, 0], lab[:, 1], lab[:, 2]
    out = np.empty_like(lab)
    out[:, 0] = c * dn + s * de
    out[:, 1] = -s * dn + c * de
    out[:, 2] = dd
    q = quat_mul(quat_conj(quat_yaw(yaw)), lab[:, 3:7])
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    out[:, 3:7] = q
    return out.astype(np.float32)


def resolve(frame, ds):
    """The label frame a dataset gets: 'heading' when asked for or, with 'auto', when the data
    has a yaw_deg column (collected data); 'world' otherwise. Raises naming the dataset when
    'heading' is asked for and yaw_deg is absent."""
    if frame not in FRAMES + ("auto",):
        raise LabelFrameError("--labels %r: expected heading, world or auto" % frame)
    stored = ds.manifest.get("label_frame", "world")
    if stored == "heading":   # written by `labels.py convert`: nothing to rotate
        if frame == "world":
            raise LabelFrameError("%s: labels are already in the heading frame (dataset.json label_frame); "
                                  "--labels world cannot undo that" % ds.root)
        return "heading-stored"
    if stored != "world":
        raise LabelFrameError("%s: dataset.json label_frame is %r, expected world or heading" % (ds.root, stored))
    has_yaw = "yaw_deg" in ds.columns
    if frame == "auto":
        return "heading" if has_yaw else "world"
    if frame == "heading" and not has_yaw:
        raise LabelFrameError("%s: --labels heading needs a yaw_deg column (the heading at frame k, "
                              "degrees) in %s; this dataset has none (use --labels world)" % (ds.root, ds.labels_path))
    return frame


def apply(frame, ds):
    """Replaces ds.labels by the labels in `frame` (after resolve); returns the frame used."""
    used = resolve(frame, ds)
    if used == "heading":
        ds.labels = to_heading_frame(ds.labels, ds.columns["yaw_deg"])
    return "heading" if used == "heading-stored" else used


def convert(src, dst):
    """Writes dataset dst = src with heading-frame labels; returns the frame count."""
    import dataset as dsmod
    ds = dsmod.Dataset(src)
    if resolve("heading", ds) != "heading":
        raise LabelFrameError("%s: labels are already in the heading frame" % src)
    if ds.kind != "packed":
        raise LabelFrameError("%s: convert handles packed datasets only (frames.kind %r)" % (src, ds.kind))
    lab = to_heading_frame(ds.labels, ds.columns["yaw_deg"])
    os.makedirs(dst, exist_ok=True)
    man = dict(ds.manifest)
    frames = os.path.join(dst, "frames.bgr")
    if os.path.lexists(frames):
        os.remove(frames)
    os.symlink(os.path.relpath(os.path.abspath(ds.frames_path), os.path.abspath(dst)), frames)
    man["frames"] = {"kind": "packed", "path": "frames.bgr"}
    man["labels"] = "labels.csv"
    man["label_frame"] = "heading"
    man["converted_from"] = os.path.normpath(src)
    with open(os.path.join(dst, "labels.csv"), "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["frame", "x", "y", "z", "qw", "qx", "qy", "qz"])
        for k, row in zip(ds.ids, lab):
            w.writerow([k] + ["%.9g" % v for v in row])
    with open(os.path.join(dst, "dataset.json"), "w", encoding="utf-8") as f:
        json.dump(man, f, indent=2)
        f.write("\n")
    return len(ds)


def main(argv):
    if len(argv) != 4 or argv[1] != "convert":
        print("usage: labels.py convert SRC DST", file=sys.stderr)
        return 2
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    try:
        n = convert(argv[2], argv[3])
    except (LabelFrameError, OSError) as e:
        print("error: %s" % e, file=sys.stderr)
        return 1
    except Exception as e:  # dataset.DatasetError
        if type(e).__name__ != "DatasetError":
            raise
        print("error: %s" % e, file=sys.stderr)
        return 1
    print("%s: %d frames, heading-frame labels -> %s" % (argv[2], n, argv[3]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
