#!/usr/bin/python3
"""Synthetic MTRL dataset: a flight through a stylised forest, rendered so the labels are visible.

  /usr/bin/python3 nn/train/make_synthetic.py --frames N --size S --seed X --out DIR
      [--layout packed|ppm|bgr] [--labels csv|json] [--fps 20]

A simulated pilot flies at 0.5-1.5 m/s through a gap between trunks. Frame k is rendered from
the pose at k (pinhole camera on the body x axis, 90 deg horizontal field of view) and its label
is the pose at k+1 relative to k (docs/dataset.md). What the image shows decides the label:
  - horizon tilt and height        -> roll and pitch (quaternion)
  - sky colour by world azimuth and ground stripes running north -> yaw (quaternion)
  - bearing of the gap between the dark trunks -> the turn (yaw rate), so the next heading and
    the direction of the next displacement (x, y)
  - width of the gap               -> speed (length of x, y)
  - height of the bright clearing in the gap -> climb/descent (z)
plus process noise (gusts) and pixel noise that no image can predict.
"""

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import dataset as ds  # noqa: E402

HFOV_RAD = math.radians(90.0)
GRAVITY = 9.80665                  # m/s^2
YAW_RATE_PER_BEARING = 1.2         # 1/s: yaw rate commanded per radian of gap bearing
CLIMB_PER_ELEVATION = 3.0          # m/s per radian of clearing elevation
SPEED_MIN, SPEED_MAX = 0.5, 1.5    # m/s
GAP_MIN, GAP_MAX = math.radians(8.0), math.radians(22.0)   # half-width of the gap
BEARING_MAX = math.radians(35.0)   # gap stays within the field of view
ELEVATION_MAX = math.radians(12.0)
ALT_MIN, ALT_MAX = 1.0, 5.0        # m above ground, under the canopy
ATT_DECAY = 0.9                    # per frame: roll/pitch relax toward the commanded values
GUST_SIGMA = math.radians(0.6)     # per frame roll/pitch disturbance
STRIPE_PERIOD_M = 1.5
FOG_DISTANCE_M = 25.0
PIXEL_NOISE = 4.0                  # grey levels (1 sigma)


def quat_from_euler(yaw, pitch, roll):
    """ZYX Euler (yaw about D, pitch about E', roll about N'') -> Hamilton (w,x,y,z) body-to-world."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return np.array([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])


def rot_from_euler(yaw, pitch, roll):
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


class Renderer:
    def __init__(self, size):
        self.size = size
        f = (size / 2.0) / math.tan(HFOV_RAD / 2.0)
        c = (size - 1) / 2.0
        u, v = np.meshgrid(np.arange(size), np.arange(size))
        rays = np.stack([np.ones_like(u, dtype=np.float64), (u - c) / f, (v - c) / f], axis=-1)
        self.rays_body = rays / np.linalg.norm(rays, axis=-1, keepdims=True)   # FRD, (S,S,3)

    def render(self, st, scene, rng):
        r = self.rays_body @ rot_from_euler(st["yaw"], st["pitch"], st["roll"]).T  # NED rays
        dn, de, dd = r[..., 0], r[..., 1], r[..., 2]
        az = np.arctan2(de, dn)
        elev = -np.arcsin(np.clip(dd, -1.0, 1.0))      # up is positive
        img = np.zeros(r.shape, dtype=np.float64)      # B, G, R in 0..255

        # sky: hue turns with world azimuth (north blue-green, east blue-magenta, ...)
        sky = elev >= 0
        up = np.clip(elev / (math.pi / 2), 0, 1)
        img[..., 0] = np.where(sky, 170 + 60 * np.cos(az) - 40 * up, 0)
        img[..., 1] = np.where(sky, 130 + 70 * np.sin(az) - 30 * up, 0)
        img[..., 2] = np.where(sky, 90 + 50 * up, 0)

        # ground: stripes along north (constant east period), fogged toward the horizon colour
        ground = ~sky
        t = np.where(ground, st["alt"] / np.maximum(dd, 1e-6), 0.0)
        east = st["e"] + t * de
        stripe = 0.5 + 0.5 * np.sin(2 * math.pi * east / STRIPE_PERIOD_M)
        fog = np.exp(-t / FOG_DISTANCE_M)
        for ch, (a, b, haze) in enumerate(((40, 30, 120), (90, 150, 120), (60, 70, 120))):
            g = a + (b - a) * stripe
            img[..., ch] = np.where(ground, g * fog + haze * (1 - fog), img[..., ch])

        # trunks: dark vertical bands at bearings relative to the heading, none inside the gap
        rel = (az - st["yaw"] + math.pi) % (2 * math.pi) - math.pi
        bearing, gap = scene["bearing"], scene["gap"]
        trunk = np.zeros(rel.shape, dtype=bool)
        shade = np.zeros(rel.shape)
        for centre, half, tone in scene["trunks"]:
            m = np.abs(rel - centre) < half
            trunk |= m
            shade = np.where(m, tone, shade)
        trunk &= np.abs(rel - bearing) > gap
        for ch, base in enumerate((25, 40, 55)):
            img[..., ch] = np.where(trunk, base + shade, img[..., ch])

        # clearing: bright disc in the gap at the elevation the pilot climbs toward
        dist = np.hypot(rel - bearing, elev - scene["elevation"])
        disc = (dist < 0.55 * gap) & ~trunk
        for ch, val in enumerate((200, 235, 245)):
            img[..., ch] = np.where(disc, val, img[..., ch])

        img *= scene["brightness"]
        img += rng.normal(0, PIXEL_NOISE, img.shape)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def make_trunks(rng, bearing, gap):
    """Trunks around the gap out to the edge of the view (and a little beyond for roll)."""
    trunks = []
    for side in (-1, 1):
        edge = bearing + side * gap
        for _ in range(12):
            half = rng.uniform(math.radians(2), math.radians(7))
            centre = edge + side * (half + rng.uniform(0, math.radians(5)))
            trunks.append((centre, half, rng.uniform(-15, 25)))
            edge = centre + side * half
            if abs(edge) > math.radians(75):
                break
    return trunks


def ou(x, mean, theta, sigma, lo, hi, rng):
    """One step of a bounded Ornstein-Uhlenbeck process."""
    x = x + theta * (mean - x) + sigma * rng.normal()
    return min(max(x, lo), hi)


def generate(frames, size, seed, out, layout="packed", labels="csv", fps=20.0, progress=True):
    rng = np.random.default_rng(seed)
    dt = 1.0 / fps
    rend = Renderer(size)
    w = ds.DatasetWriter(out, size, size, kind=layout, labels="labels." + labels,
                         extra={"fps": fps, "source": "nn/train/make_synthetic.py --seed %d" % seed})
    st = dict(n=0.0, e=0.0, alt=2.5, yaw=rng.uniform(-1, 1), pitch=0.0, roll=0.0)
    bearing, elevation = 0.0, 0.0
    gap = 0.5 * (GAP_MIN + GAP_MAX)
    t0 = time.time()
    last = -1.0
    for k in range(frames):
        # the scene the pilot sees at k (random processes; mean-reversion keeps yaw and altitude
        # away from the +-180 deg quaternion sign flip and inside the altitude band)
        bearing = ou(bearing, -0.35 * st["yaw"], 0.08, math.radians(4), -BEARING_MAX, BEARING_MAX, rng)
        elevation = ou(elevation, 0.08 * (2.5 - st["alt"]), 0.1, math.radians(2), -ELEVATION_MAX, ELEVATION_MAX, rng)
        gap = ou(gap, 0.5 * (GAP_MIN + GAP_MAX), 0.05, math.radians(1.2), GAP_MIN, GAP_MAX, rng)
        scene = dict(bearing=bearing, elevation=elevation, gap=gap,
                     trunks=make_trunks(rng, bearing, gap), brightness=rng.uniform(0.85, 1.15))
        img = rend.render(st, scene, rng)

        # the pilot's response: pose at k+1
        speed = SPEED_MIN + (SPEED_MAX - SPEED_MIN) * (gap - GAP_MIN) / (GAP_MAX - GAP_MIN)
        yaw_rate = YAW_RATE_PER_BEARING * bearing
        climb = CLIMB_PER_ELEVATION * elevation
        nxt = dict(st)
        nxt["yaw"] = st["yaw"] + yaw_rate * dt
        bank = math.atan(speed * yaw_rate / GRAVITY) * 6.0      # exaggerated so it is visible
        nose = -math.atan(climb / max(speed, 1e-3)) * 0.5
        nxt["roll"] = ATT_DECAY * st["roll"] + (1 - ATT_DECAY) * bank + GUST_SIGMA * rng.normal()
        nxt["pitch"] = ATT_DECAY * st["pitch"] + (1 - ATT_DECAY) * nose + GUST_SIGMA * rng.normal()
        dn = speed * math.cos(nxt["yaw"]) * dt
        de = speed * math.sin(nxt["yaw"]) * dt
        ddown = -climb * dt
        nxt["n"], nxt["e"] = st["n"] + dn, st["e"] + de
        nxt["alt"] = min(max(st["alt"] - ddown, ALT_MIN), ALT_MAX)
        ddown = -(nxt["alt"] - st["alt"])
        q = ds.quat_canonical(quat_from_euler(nxt["yaw"], nxt["pitch"], nxt["roll"]))
        w.add(img, [dn, de, ddown, q[0], q[1], q[2], q[3]])
        st = nxt
        if progress:
            now = time.time()
            if now - last >= 1.0 or k + 1 == frames:
                last = now
                done = (k + 1) / frames
                bar = "#" * int(30 * done)
                rate = (k + 1) / max(now - t0, 1e-9)
                sys.stdout.write("\rsynth [%-30s] %6d/%d frames %6.0f fr/s" % (bar, k + 1, frames, rate))
                sys.stdout.flush()
    w.close()
    if progress:
        sys.stdout.write("\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, required=True, help="number of labelled frames")
    ap.add_argument("--size", type=int, required=True, help="frame width = height in pixels")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", required=True, help="output folder (created)")
    ap.add_argument("--layout", choices=ds.FRAME_KINDS, default="packed")
    ap.add_argument("--labels", choices=("csv", "json"), default="csv")
    ap.add_argument("--fps", type=float, default=20.0)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args()
    if a.frames < 1:
        ap.error("--frames must be >= 1 (got %d)" % a.frames)
    if not (8 <= a.size <= ds.MAX_SIDE):
        ap.error("--size must be 8..%d (got %d)" % (ds.MAX_SIDE, a.size))
    if not (a.fps > 0 and math.isfinite(a.fps)):
        ap.error("--fps must be > 0")
    generate(a.frames, a.size, a.seed, a.out, a.layout, a.labels, a.fps, progress=not a.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
