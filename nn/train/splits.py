"""World seed splits for the Python tools: sitl/splits/splits.json, the one place they are
declared (the C++ tools read it through CMake). A dataset names its worlds in its manifest
(canopy-collect: "world_seeds": [first, last], or "worlds": ["forest:3", ...] when relabelled);
a dataset without either (synthetic data) has none."""

import json
import os

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "sitl", "splits", "splits.json")
NAMES = ("train", "validation", "test")


class SplitError(Exception):
    pass


def load(path=PATH):
    """{name: (first, last or None)} from splits.json."""
    try:
        with open(path, encoding="utf-8") as f:
            j = json.load(f)
        return {n: (int(j[n][0]), None if j[n][1] is None else int(j[n][1])) for n in NAMES}
    except (OSError, ValueError, KeyError, TypeError, IndexError) as e:
        raise SplitError("cannot read the seed splits %s (%s)" % (os.path.normpath(path), e))


def split_of(seed, ranges):
    for n in NAMES:
        first, last = ranges[n]
        if seed >= first and (last is None or seed <= last):
            return n
    raise SplitError("world seed %d is in no split of %s" % (seed, os.path.normpath(PATH)))


def range_text(name, ranges):
    first, last = ranges[name]
    return "%d and up" % first if last is None else "%d-%d" % (first, last)


def world_seeds(manifest):
    """The world seeds a dataset manifest names (a list, maybe empty)."""
    if "world_seeds" in manifest:
        ws = manifest["world_seeds"]
        if not (isinstance(ws, list) and len(ws) == 2 and all(isinstance(v, int) and v >= 0 for v in ws) and ws[0] <= ws[1]):
            raise SplitError("\"world_seeds\" is not [first, last] of non-negative integers")
        return list(range(ws[0], ws[1] + 1))
    seeds = []
    for w in manifest.get("worlds", []):
        try:
            seeds.append(int(str(w).rsplit(":", 1)[1]))
        except (IndexError, ValueError):
            raise SplitError("\"worlds\" entry %r is not KIND:SEED" % (w,))
    return seeds


def check(root, manifest, allowed, role, ranges):
    """Raises SplitError naming the dataset, its first world outside `allowed` (split names) and
    that world's split."""
    try:
        seeds = world_seeds(manifest)
    except SplitError as e:
        raise SplitError("%s: %s" % (root, e))
    for s in seeds:
        n = split_of(s, ranges)
        if n not in allowed:
            raise SplitError("%s: world %d is a %s world (%s, sitl/splits/splits.json); %s takes %s worlds only" % (
                root, s, n, range_text(n, ranges), role, " or ".join("%s (%s)" % (a, range_text(a, ranges)) for a in allowed)))
