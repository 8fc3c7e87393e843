#!/usr/bin/python3
"""Reader and validator for the Canopy MTRL dataset format (docs/dataset.md).

A dataset is a folder with a manifest (dataset.json), one label table (labels.csv or
labels.json) and frames stored as PPM files, raw BGR files or one packed BGR file. Row k holds
frame k and the pose at k+1 relative to k: x, y, z (NED metres) and the attitude quaternion at
k+1 (qw, qx, qy, qz, Hamilton, body-to-world).

Every problem found is reported with the file and the row (line) it is in; nothing is clamped
or skipped silently. Command line:  /usr/bin/python3 nn/train/dataset.py check DIR
"""

import csv
import json
import math
import os
import sys

import numpy as np

FORMAT_NAME = "canopy-mtrl-dataset"
FORMAT_VERSION = 1
MANIFEST = "dataset.json"
LABEL_COLUMNS = ("x", "y", "z", "qw", "qx", "qy", "qz")
FRAME_KINDS = ("ppm", "bgr", "packed")
QUAT_NORM_TOLERANCE = 1e-3     # |q| must be 1 within this
# Optional numeric columns the trainer may use (heading-frame labels need yaw_deg, the heading
# at frame k in degrees, as canopy-collect writes it). Read when every row has them; a value
# that is present but not a finite number is an error naming the row.
OPTIONAL_COLUMNS = ("yaw_deg",)
MAX_SIDE = 4096                # largest accepted frame width/height in pixels
MAX_REPORTED_ERRORS = 20       # the error message lists at most this many problems


class DatasetError(Exception):
    """Raised with a message naming every bad file/row found (up to MAX_REPORTED_ERRORS)."""

    def __init__(self, problems):
        self.problems = list(problems)
        shown = self.problems[:MAX_REPORTED_ERRORS]
        more = len(self.problems) - len(shown)
        text = "invalid dataset:\n  " + "\n  ".join(shown)
        if more > 0:
            text += "\n  ... and %d more problem(s)" % more
        super().__init__(text)


# --------------------------------------------------------------------------------------------
# PPM / raw frame I/O


def _read_ppm_token(data, pos):
    """Returns (token bytes, next position) skipping whitespace and '#' comments."""
    n = len(data)
    while pos < n:
        c = data[pos:pos + 1]
        if c == b"#":
            while pos < n and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
        elif c.isspace():
            pos += 1
        else:
            break
    start = pos
    while pos < n and not data[pos:pos + 1].isspace() and data[pos:pos + 1] != b"#":
        pos += 1
    return data[start:pos], pos


def parse_ppm(data, name="<ppm>"):
    """Parses a binary PPM (P6, maxval 255). Returns an HxWx3 uint8 array in BGR order.
    Raises ValueError naming the problem."""
    if data[:2] != b"P6":
        raise ValueError("%s: not a binary PPM (magic %r, expected b'P6')" % (name, data[:2]))
    pos = 2
    fields = []
    for what in ("width", "height", "maxval"):
        tok, pos = _read_ppm_token(data, pos)
        if not tok.isdigit():
            raise ValueError("%s: PPM %s is %r, not a positive integer" % (name, what, tok))
        fields.append(int(tok))
    w, h, maxval = fields
    if maxval != 255:
        raise ValueError("%s: PPM maxval is %d; only 255 (8-bit) is supported" % (name, maxval))
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise ValueError("%s: PPM size %dx%d out of range 1..%d" % (name, w, h, MAX_SIDE))
    if pos >= len(data) or not data[pos:pos + 1].isspace():
        raise ValueError("%s: PPM header not followed by a single whitespace byte" % name)
    pos += 1
    need = w * h * 3
    have = len(data) - pos
    if have < need:
        raise ValueError("%s: PPM truncated: %d pixel bytes, %dx%dx3 needs %d" % (name, have, w, h, need))
    if have > need:
        raise ValueError("%s: PPM has %d trailing bytes after the pixels" % (name, have - need))
    rgb = np.frombuffer(data, dtype=np.uint8, count=need, offset=pos).reshape(h, w, 3)
    return np.ascontiguousarray(rgb[:, :, ::-1])


def write_ppm(path, bgr):
    """Writes an HxWx3 uint8 BGR array as a binary PPM (which stores RGB)."""
    h, w, _ = bgr.shape
    with open(path, "wb") as f:
        f.write(b"P6\n%d %d\n255\n" % (w, h))
        f.write(np.ascontiguousarray(bgr[:, :, ::-1]).tobytes())


def read_ppm(path):
    with open(path, "rb") as f:
        return parse_ppm(f.read(), path)


def quat_canonical(q):
    """Quaternions q and -q are the same rotation; labels use the one with qw >= 0."""
    q = np.asarray(q, dtype=np.float64)
    return -q if q[0] < 0 else q


# --------------------------------------------------------------------------------------------
# Dataset


class Dataset:
    """A validated dataset. images(idx) -> uint8 (n,H,W,3) BGR; labels -> float32 (N,7)."""

    def __init__(self, root, check_frames=True):
        self.root = root
        problems = []
        man_path = os.path.join(root, MANIFEST)
        if not os.path.isdir(root):
            raise DatasetError(["%s: not a directory" % root])
        try:
            with open(man_path, "r", encoding="utf-8") as f:
                man = json.load(f)
        except FileNotFoundError:
            raise DatasetError(["%s: manifest missing" % man_path])
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DatasetError(["%s: not valid JSON (%s)" % (man_path, e)])
        if not isinstance(man, dict):
            raise DatasetError(["%s: top level must be a JSON object" % man_path])
        self.manifest = man
        self._check_manifest(man, man_path)  # raises on any manifest problem
        self.width = man["width"]
        self.height = man["height"]
        self.kind = man["frames"]["kind"]
        self.frames_path = os.path.join(root, man["frames"]["path"])
        self.labels_path = os.path.join(root, man["labels"])
        self.frame_bytes = self.width * self.height * 3

        self.columns = {}      # optional column name -> float64 array, one value per row
        ids, files, labels = self._read_labels(self.labels_path, problems)
        self.ids = ids
        self.files = files
        self.labels = np.asarray(labels, dtype=np.float32).reshape(-1, 7)
        self._packed = None
        if self.kind == "packed":
            self._open_packed(problems)
        elif check_frames:
            for k, fname in zip(ids, files):
                self._check_frame_file(k, fname, problems)
        if problems:
            raise DatasetError(problems)

    # -- manifest ------------------------------------------------------------------------------
    @staticmethod
    def _check_manifest(man, man_path):
        p = []
        if man.get("format") != FORMAT_NAME:
            p.append("%s: \"format\" is %r, expected %r" % (man_path, man.get("format"), FORMAT_NAME))
        if man.get("version") != FORMAT_VERSION:
            p.append("%s: \"version\" is %r, this reader supports %d" % (man_path, man.get("version"), FORMAT_VERSION))
        for key in ("width", "height"):
            v = man.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or not (1 <= v <= MAX_SIDE):
                p.append("%s: \"%s\" is %r, expected an integer 1..%d" % (man_path, key, v, MAX_SIDE))
        if man.get("channels", 3) != 3:
            p.append("%s: \"channels\" is %r; frames are 3-channel BGR" % (man_path, man.get("channels")))
        fr = man.get("frames")
        if not isinstance(fr, dict):
            p.append("%s: \"frames\" must be an object {\"kind\": ..., \"path\": ...}" % man_path)
        else:
            if fr.get("kind") not in FRAME_KINDS:
                p.append("%s: frames.kind is %r, expected one of %s" % (man_path, fr.get("kind"), ", ".join(FRAME_KINDS)))
            if not isinstance(fr.get("path"), str) or not fr.get("path"):
                p.append("%s: frames.path must be a non-empty string" % man_path)
        lab = man.get("labels")
        if not isinstance(lab, str) or not (lab.endswith(".csv") or lab.endswith(".json")):
            p.append("%s: \"labels\" is %r, expected a file name ending in .csv or .json" % (man_path, lab))
        if p:
            raise DatasetError(p)

    # -- labels --------------------------------------------------------------------------------
    def _read_labels(self, path, problems):
        need_file = self.kind != "packed"
        rows = []  # (where, dict of column -> raw value)
        if not os.path.isfile(path):
            problems.append("%s: label file missing" % path)
            return [], [], []
        if path.endswith(".csv"):
            with open(path, "r", encoding="utf-8", newline="") as f:
                reader = csv.reader(f)
                try:
                    header = next(reader)
                except StopIteration:
                    problems.append("%s: empty file (no header line)" % path)
                    return [], [], []
                header = [h.strip() for h in header]
                required = ["frame"] + (["file"] if need_file else []) + list(LABEL_COLUMNS)
                missing = [c for c in required if c not in header]
                if missing:
                    problems.append("%s line 1: header lacks column(s) %s (has %s)" % (path, ", ".join(missing), ",".join(header)))
                    return [], [], []
                for lineno, fields in enumerate(reader, start=2):
                    if not fields or (len(fields) == 1 and not fields[0].strip()):
                        continue
                    where = "%s line %d" % (path, lineno)
                    if len(fields) != len(header):
                        problems.append("%s: %d fields, header has %d" % (where, len(fields), len(header)))
                        continue
                    rows.append((where, dict(zip(header, [x.strip() for x in fields]))))
        else:
            try:
                with open(path, "r", encoding="utf-8") as f:
                    data = json.load(f)
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                problems.append("%s: not valid JSON (%s)" % (path, e))
                return [], [], []
            if not isinstance(data, list):
                problems.append("%s: top level must be a JSON array of row objects" % path)
                return [], [], []
            for i, obj in enumerate(data):
                where = "%s row %d" % (path, i)
                if not isinstance(obj, dict):
                    problems.append("%s: not a JSON object" % where)
                    continue
                rows.append((where, obj))
        ids, files, labels = [], [], []
        optional = {c: [] for c in OPTIONAL_COLUMNS if rows and all(c in r for _, r in rows)}
        seen = {}
        for where, r in rows:
            ok = True
            fid = r.get("frame")
            try:
                if isinstance(fid, bool) or isinstance(fid, float):
                    raise ValueError
                k = int(fid)
                if k < 0 or str(fid).strip() != str(k):
                    raise ValueError
            except (TypeError, ValueError):
                problems.append("%s: frame is %r, not a non-negative integer" % (where, fid))
                ok = False
                k = None
            if k is not None:
                if k in seen:
                    problems.append("%s: frame %d repeated (first at %s)" % (where, k, seen[k]))
                    ok = False
                else:
                    seen[k] = where
            fname = r.get("file", "")
            if need_file:
                if not isinstance(fname, str) or not fname:
                    problems.append("%s: file is empty; frames.kind %r needs a file per row" % (where, self.kind))
                    ok = False
                elif os.path.isabs(fname) or ".." in fname.replace("\\", "/").split("/"):
                    problems.append("%s: file %r must be a plain path inside the frames folder" % (where, fname))
                    ok = False
            vals = []
            for c in LABEL_COLUMNS:
                raw = r.get(c)
                if raw is None or (isinstance(raw, str) and raw == ""):
                    problems.append("%s: %s missing" % (where, c))
                    ok = False
                    continue
                try:
                    if isinstance(raw, bool):
                        raise ValueError
                    v = float(raw)
                except (TypeError, ValueError):
                    problems.append("%s: %s is %r, not a number" % (where, c, raw))
                    ok = False
                    continue
                if not math.isfinite(v):
                    problems.append("%s: %s is %r, not finite" % (where, c, raw))
                    ok = False
                    continue
                vals.append(v)
            if ok:
                n = math.sqrt(sum(v * v for v in vals[3:]))
                if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
                    problems.append("%s: quaternion (qw,qx,qy,qz) has norm %.6f, expected 1 +- %g"
                                    % (where, n, QUAT_NORM_TOLERANCE))
                    ok = False
            opt_vals = {}
            for c in optional:
                raw = r.get(c)
                try:
                    if isinstance(raw, bool):
                        raise ValueError
                    v = float(raw)
                except (TypeError, ValueError):
                    problems.append("%s: %s is %r, not a number" % (where, c, raw))
                    ok = False
                    continue
                if not math.isfinite(v):
                    problems.append("%s: %s is %r, not finite" % (where, c, raw))
                    ok = False
                    continue
                opt_vals[c] = v
            if ok:
                ids.append(k)
                files.append(fname if need_file else "")
                labels.append(vals)
                for c in optional:
                    optional[c].append(opt_vals[c])
        if not rows and not problems:
            problems.append("%s: no label rows" % path)
        self.columns = {c: np.asarray(v, dtype=np.float64) for c, v in optional.items()}
        return ids, files, labels

    # -- frames --------------------------------------------------------------------------------
    def _check_frame_file(self, k, fname, problems):
        path = os.path.join(self.frames_path, fname)
        if not os.path.isfile(path):
            problems.append("%s: frame %d file missing" % (path, k))
            return
        if self.kind == "bgr":
            size = os.path.getsize(path)
            if size != self.frame_bytes:
                problems.append("%s: frame %d raw BGR file has %d bytes, %dx%dx3 needs %d"
                                % (path, k, size, self.width, self.height, self.frame_bytes))
            return
        try:
            img = read_ppm(path)
        except ValueError as e:
            problems.append("%s (frame %d)" % (e, k))
            return
        if img.shape[:2] != (self.height, self.width):
            problems.append("%s: frame %d is %dx%d, manifest says %dx%d"
                            % (path, k, img.shape[1], img.shape[0], self.width, self.height))

    def _open_packed(self, problems):
        path = self.frames_path
        if not os.path.isfile(path):
            problems.append("%s: packed frame file missing" % path)
            return
        size = os.path.getsize(path)
        if size % self.frame_bytes != 0:
            problems.append("%s: packed file has %d bytes, not a multiple of one %dx%dx3 frame (%d)"
                            % (path, size, self.width, self.height, self.frame_bytes))
            return
        count = size // self.frame_bytes
        for k in self.ids:
            if k >= count:
                problems.append("%s: label row for frame %d, but the packed file holds frames 0..%d"
                                % (self.labels_path, k, count - 1))
                if len(problems) > MAX_REPORTED_ERRORS:
                    return
        if count:
            self._packed = np.memmap(path, dtype=np.uint8, mode="r",
                                     shape=(count, self.height, self.width, 3))

    # -- access --------------------------------------------------------------------------------
    def __len__(self):
        return len(self.ids)

    def image(self, i):
        """Frame of row i as HxWx3 uint8 BGR."""
        k = self.ids[i]
        if self.kind == "packed":
            return np.asarray(self._packed[k])
        path = os.path.join(self.frames_path, self.files[i])
        if self.kind == "bgr":
            with open(path, "rb") as f:
                data = f.read()
            if len(data) != self.frame_bytes:
                raise DatasetError(["%s: frame %d raw BGR file has %d bytes, needs %d" % (path, k, len(data), self.frame_bytes)])
            return np.frombuffer(data, dtype=np.uint8).reshape(self.height, self.width, 3)
        try:
            img = read_ppm(path)
        except ValueError as e:
            raise DatasetError([str(e)])
        if img.shape[:2] != (self.height, self.width):
            raise DatasetError(["%s: frame %d is %dx%d, manifest says %dx%d" % (path, k, img.shape[1], img.shape[0], self.width, self.height)])
        return img

    def images(self, rows):
        out = np.empty((len(rows), self.height, self.width, 3), dtype=np.uint8)
        for j, i in enumerate(rows):
            out[j] = self.image(i)
        return out


class Concat:
    """The union of several validated datasets with the same frame size, read like one Dataset:
    row i of the union is row i - offset[m] of member m (members in the order given). labels is
    the members' labels concatenated when the Concat is made (apply a label frame to every
    member first); images(rows) returns the frames in the order of rows, each read from its
    member. columns holds the optional columns every member has."""

    def __init__(self, members):
        self.members = list(members)
        if not self.members:
            raise DatasetError(["no datasets to join"])
        self.width, self.height = self.members[0].width, self.members[0].height
        bad = ["%s: %dx%d frames, %s has %dx%d" % (m.root, m.width, m.height, self.members[0].root,
                                                  self.width, self.height)
               for m in self.members[1:] if (m.width, m.height) != (self.width, self.height)]
        if bad:
            raise DatasetError(bad)
        self.root = " + ".join(m.root for m in self.members)
        self.roots = [m.root for m in self.members]
        self.offsets = np.cumsum([0] + [len(m) for m in self.members])   # member m: rows offsets[m]..offsets[m+1]-1
        self.labels = np.concatenate([np.asarray(m.labels, dtype=np.float32).reshape(-1, 7)
                                      for m in self.members], axis=0)
        common = set(self.members[0].columns)
        for m in self.members[1:]:
            common &= set(m.columns)
        self.columns = {c: np.concatenate([m.columns[c] for m in self.members]) for c in sorted(common)}

    def __len__(self):
        return int(self.offsets[-1])

    def locate(self, rows):
        """(member index, row within that member) arrays for union rows; IndexError if out of range."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        if rows.size and (rows.min() < 0 or rows.max() >= len(self)):
            raise IndexError("row out of range 0..%d" % (len(self) - 1))
        member = np.searchsorted(self.offsets, rows, side="right") - 1
        return member, rows - self.offsets[member]

    def image(self, i):
        m, r = self.locate([i])
        return self.members[m[0]].image(int(r[0]))

    def images(self, rows):
        member, local = self.locate(rows)
        out = np.empty((len(member), self.height, self.width, 3), dtype=np.uint8)
        for m in np.unique(member):
            at = np.nonzero(member == m)[0]          # positions in the output, in the given order
            out[at] = self.members[m].images(local[at])
        return out


# --------------------------------------------------------------------------------------------
# Writer (used by the synthetic generator; the SITL collector writes the same layout)


class DatasetWriter:
    """Writes frames + labels in the documented layout. kind: ppm | bgr | packed."""

    def __init__(self, root, width, height, kind="packed", labels="labels.csv", extra=None):
        if kind not in FRAME_KINDS:
            raise ValueError("kind %r, expected one of %s" % (kind, ", ".join(FRAME_KINDS)))
        os.makedirs(root, exist_ok=True)
        self.root, self.width, self.height, self.kind = root, width, height, kind
        self.labels_name = labels
        self.rows = []
        self.frames_rel = "frames.bgr" if kind == "packed" else "frames"
        if kind == "packed":
            self._packed = open(os.path.join(root, self.frames_rel), "wb")
        else:
            os.makedirs(os.path.join(root, self.frames_rel), exist_ok=True)
            self._packed = None
        self.extra = dict(extra or {})

    def add(self, bgr, label):
        assert bgr.shape == (self.height, self.width, 3) and bgr.dtype == np.uint8
        k = len(self.rows)
        fname = ""
        if self.kind == "packed":
            self._packed.write(np.ascontiguousarray(bgr).tobytes())
        elif self.kind == "bgr":
            fname = "%06d.bgr" % k
            with open(os.path.join(self.root, self.frames_rel, fname), "wb") as f:
                f.write(np.ascontiguousarray(bgr).tobytes())
        else:
            fname = "%06d.ppm" % k
            write_ppm(os.path.join(self.root, self.frames_rel, fname), bgr)
        self.rows.append((k, fname, [float(v) for v in label]))

    def close(self):
        if self._packed:
            self._packed.close()
        lab_path = os.path.join(self.root, self.labels_name)
        if self.labels_name.endswith(".csv"):
            with open(lab_path, "w", encoding="utf-8", newline="") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(["frame", "file"] + list(LABEL_COLUMNS))
                for k, fname, lab in self.rows:
                    w.writerow([k, fname] + ["%.9g" % v for v in lab])
        else:
            with open(lab_path, "w", encoding="utf-8") as f:
                json.dump([dict(frame=k, file=fname, **dict(zip(LABEL_COLUMNS, lab))) for k, fname, lab in self.rows], f, indent=0)
        man = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "width": self.width,
               "height": self.height, "channels": 3,
               "frames": {"kind": self.kind, "path": self.frames_rel}, "labels": self.labels_name}
        man.update(self.extra)
        with open(os.path.join(self.root, MANIFEST), "w", encoding="utf-8") as f:
            json.dump(man, f, indent=2)
            f.write("\n")


def main(argv):
    if len(argv) != 3 or argv[1] != "check":
        sys.stderr.write("usage: dataset.py check DIR\n")
        return 2
    try:
        ds = Dataset(argv[2])
    except DatasetError as e:
        sys.stderr.write("%s\n" % e)
        return 1
    lab = ds.labels
    print("%s: %d frames %dx%d (%s), labels %s" % (argv[2], len(ds), ds.width, ds.height, ds.kind,
                                                   os.path.basename(ds.labels_path)))
    for j, c in enumerate(LABEL_COLUMNS):
        print("  %-2s min %+.5f max %+.5f mean %+.5f" % (c, lab[:, j].min(), lab[:, j].max(), lab[:, j].mean()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
