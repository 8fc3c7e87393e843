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
"""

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
    return used
