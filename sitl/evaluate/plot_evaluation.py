#!/usr/bin/python3
"""Plots of a canopy-evaluate run (sitl/evaluate): called by canopy-evaluate with its --out DIR.

DIR/routes_ENV.png: top-down routes (north up) over the obstacle map, one panel per method and
seed; the fence, the firmware's own geofence (a dotted circle round the arming point, when
--fw-fence set one), obstacles (collision circles), ground relief as shading, interventions as red
crosses. DIR/predictions_METHOD.png: histograms of the network's predicted x (forward) and y
(right) per environment, from the firmware's --network-log. DIR/density.png (when --envs has a
forest at two or more stem densities, forest@D): reliability and area per flight against the
density, one line per method.
Usage: plot_evaluation.py DIR
"""
import csv
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

DPI = 72
ROUTES_DPI = 56   # many panels: keep the PNGs small


def read_track(path):
    """North, east, intervening per row, and the (north, east) where the vehicle armed."""
    n, e, iv = [], [], []
    armed_at = None
    with open(path) as f:
        r = csv.DictReader(f)
        for row in r:
            n.append(float(row["n_m"]))
            e.append(float(row["e_m"]))
            iv.append(row.get("intervening", "0") == "1")
            if armed_at is None and row.get("arm_switch") == "1":
                armed_at = (n[-1], e[-1])
    return n, e, iv, armed_at


def read_predictions(path):
    xs, ys = [], []
    if not os.path.exists(path):
        return xs, ys
    with open(path) as f:
        for row in csv.DictReader(f):
            try:
                x, y = float(row["x"]), float(row["y"])
            except (KeyError, ValueError):
                continue
            if math.isfinite(x) and math.isfinite(y):
                xs.append(x)
                ys.append(y)
    return xs, ys


def draw_map(ax, m):
    g = m["ground"]
    lim = m["fence_half_size_m"]
    heights = g["height_m"]
    lo = min(min(r) for r in heights)
    hi = max(max(r) for r in heights)
    if hi - lo > 2.0:   # relief worth showing (mountain)
        ext = [g["origin_m"], g["origin_m"] + g["step_m"] * (g["n"] - 1)]
        # heights[i][k]: north index i, east index k; image x = east, y = north.
        ax.imshow(heights, origin="lower", extent=[ext[0], ext[1], ext[0], ext[1]], cmap="Greys", alpha=0.45)
    min_r = lim / 120.0   # keep thin poles visible at the map's scale
    circles = [Circle((c[1], c[0]), max(c[2], min_r)) for c in m["obstacles_ne_r"]]
    ax.add_collection(PatchCollection(circles, facecolor="#3b6e2f", edgecolor="none", alpha=0.8))
    ax.add_patch(Rectangle((-lim, -lim), 2 * lim, 2 * lim, fill=False, edgecolor="black", linestyle="--", linewidth=0.8))
    ax.set_xlim(-lim - 5, lim + 5)
    ax.set_ylim(-lim - 5, lim + 5)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def density_of(env):
    """(kind, density scale) of an --envs name: 'forest@2' -> ('forest', 2.0), 'plain' -> ('plain', 1.0)."""
    kind, _, scale = env.partition("@")
    return kind, float(scale) if scale else 1.0


def density_sweep(t):
    """{kind: {method: [(density, reliability or None, area per flight)]}} for the kinds flown at
    two or more densities."""
    by_kind = {}
    for env in t["envs"]:
        kind, d = density_of(env)
        by_kind.setdefault(kind, []).append((d, env))
    sweep = {}
    for kind, points in by_kind.items():
        if len(points) < 2:
            continue
        rows = {(r["method"], r["env"]): r for r in t["table"]}
        for m in t["methods"]:
            line = []
            for d, env in sorted(points):
                r = rows.get((m["name"], env))
                if r:
                    line.append((d, r["reliability_pct"], r.get("area_m2", 0.0)))
            sweep.setdefault(kind, {})[m["name"]] = line
    return sweep


def plot_density(sweep, path):
    fig, axes = plt.subplots(len(sweep), 2, figsize=(8, 3 * len(sweep)), squeeze=False)
    for k, (kind, lines) in enumerate(sorted(sweep.items())):
        for method, line in lines.items():
            xs = [p[0] for p in line]
            axes[k][0].plot(xs, [p[1] if p[1] is not None else float("nan") for p in line], "o-", label=method)
            axes[k][1].plot(xs, [p[2] for p in line], "o-", label=method)
        axes[k][0].set_ylabel("reliability (%)")
        axes[k][1].set_ylabel("area per flight (m2)")
        for ax in axes[k]:
            ax.set_xlabel("%s stem density (x the training forest)" % kind)
            ax.tick_params(labelsize=7)
        axes[k][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    out = sys.argv[1]
    with open(os.path.join(out, "table.json")) as f:
        t = json.load(f)
    methods = [m["name"] for m in t["methods"]]
    envs = t["envs"]
    seeds = t["seeds"]
    flights = {(f["method"], f["env"], f["seed"]): f for f in t["flights"]}
    written = []
    for env in envs:
        fig, axes = plt.subplots(len(seeds), len(methods), figsize=(3.6 * len(methods), 3.6 * len(seeds)), squeeze=False)
        for si, seed in enumerate(seeds):
            with open(os.path.join(out, "maps", "%s-s%d.json" % (env, seed))) as f:
                m = json.load(f)
            for mi, method in enumerate(methods):
                ax = axes[si][mi]
                draw_map(ax, m)
                fl = flights.get((method, env, seed))
                title = "%s, %s seed %d" % (method, env, seed)
                track = os.path.join(out, fl["dir"], "track.csv") if fl else None
                if fl and os.path.exists(track):
                    n, e, _, armed_at = read_track(track)
                    ax.plot(e, n, color="#1f4fd1", linewidth=0.8)
                    radius = t.get("fw_fence_m", {}).get(env, 0.0)
                    if radius > 0 and armed_at is not None:   # the firmware's fence is round its home
                        ax.add_patch(Circle((armed_at[1], armed_at[0]), radius, fill=False, edgecolor="#8a5a00",
                                            linestyle=":", linewidth=0.8))
                    sim_path = os.path.join(out, fl["dir"], "sim.json")
                    if os.path.exists(sim_path):
                        with open(sim_path) as f:
                            sim = json.load(f)
                        evs = sim.get("interventions", {}).get("events", [])
                        ax.plot([v["position_ned_m"][1] for v in evs], [v["position_ned_m"][0] for v in evs], "x",
                                color="red", markersize=4)
                    title += "\n%.0f m, NI %d" % (fl["distance_m"], fl["ni"])
                    if not fl["ok"]:
                        title += " (failed)"
                ax.plot([0], [0], "^", color="orange", markersize=5)
                ax.set_title(title, fontsize=8)
                ax.tick_params(labelsize=7)
        fig.tight_layout()
        path = os.path.join(out, "routes_%s.png" % env)
        fig.savefig(path, dpi=ROUTES_DPI)
        plt.close(fig)
        written.append(path)
    for method in methods:
        fig, axes = plt.subplots(1, 2, figsize=(8, 3))
        for env in envs:
            xs, ys = [], []
            for seed in seeds:
                fl = flights.get((method, env, seed))
                if fl:
                    x, y = read_predictions(os.path.join(out, fl["dir"], "network.csv"))
                    xs += x
                    ys += y
            if xs:
                axes[0].hist(xs, bins=50, histtype="step", density=True, label="%s (%d)" % (env, len(xs)))
                axes[1].hist(ys, bins=50, histtype="step", density=True, label=env)
        axes[0].set_xlabel("predicted x, forward (m per frame)")
        axes[1].set_xlabel("predicted y, right (m per frame)")
        for ax in axes:
            ax.set_ylabel("density")
            ax.tick_params(labelsize=7)
        axes[0].legend(fontsize=7)
        fig.suptitle("%s: network outputs in flight" % method, fontsize=9)
        fig.tight_layout()
        path = os.path.join(out, "predictions_%s.png" % method)
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        written.append(path)
    sweep = density_sweep(t)
    if sweep:
        path = os.path.join(out, "density.png")
        plot_density(sweep, path)
        written.append(path)
    print("wrote %d plots: %s" % (len(written), ", ".join(os.path.basename(p) for p in written)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
