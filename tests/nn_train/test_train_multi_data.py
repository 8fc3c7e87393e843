#!/usr/bin/python3
"""Training on several datasets (--data repeated) and fine-tuning (--init), on tiny sets:
- dataset.Concat: its length is the sum, labels are the members' in order, images(rows) returns
  each row's frame from its member in the order the rows were given; unequal frame sizes refused;
- train.py --data B --data A trains on the union: frame counts add up, history.json lists both
  paths, and every training batch pairs each frame with its own label while drawing rows from
  both sets (B's frames and labels are unlike anything in A);
- --resume of a run stopped mid-epoch on two sets ends with the uninterrupted run's weights;
  resuming with a different set of --data is refused;
- --init starts from an earlier run's weights (the first validation loss is that run's final
  one; fresh optimiser and step count) and refuses a checkpoint of another arch, label frame,
  preset or topology, a missing or unreadable file, and --init with --resume;
- sets whose label frames differ (one with yaw_deg, one without) or whose frame size is not
  the preset's are refused naming the dataset.
"""

import json
import os
import shutil

import nntest

nntest.need_torch()
import numpy as np  # noqa: E402
import torch  # noqa: E402
import dataset as dsmod  # noqa: E402
import model as mdl  # noqa: E402
import train  # noqa: E402

B_X = 10.0          # every label of set B moves 10 m forward: no synthetic frame does
B_PIXEL = 200       # and every frame of set B is one flat grey
work = nntest.workdir("multi")


def synthetic(name, frames, seed, size=64):
    out = os.path.join(work, name)
    nntest.py("make_synthetic.py", "--frames", str(frames), "--size", str(size), "--seed", str(seed),
              "--out", out, "--quiet")
    return out


def flat_set(name, frames):
    out = os.path.join(work, name)
    w = dsmod.DatasetWriter(out, 64, 64, kind="packed")
    for _ in range(frames):
        w.add(np.full((64, 64, 3), B_PIXEL, dtype=np.uint8), [B_X, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    w.close()
    return out


def with_yaw(src, name):
    """Copy of dataset src whose labels.csv has a yaw_deg column (as canopy-collect writes)."""
    out = os.path.join(work, name)
    shutil.copytree(src, out)
    path = os.path.join(out, "labels.csv")
    lines = open(path, encoding="utf-8").read().splitlines()
    rows = [lines[0] + ",yaw_deg"] + ["%s,%d" % (l, 7 * k) for k, l in enumerate(lines[1:])]
    open(path, "w", encoding="utf-8").write("\n".join(rows) + "\n")
    return out


train_here = nntest.train_here


A = synthetic("A", 96, 5)   # 96 forest frames
B = flat_set("B", 48)       # 48 flat frames, x = 10 m
common = ["--preset", "f405", "--epochs", "1", "--threads", "1", "--batch", "16", "--seed", "3",
          "--progress-period", "0", "--ckpt-every", "1000"]

# -- Concat ----------------------------------------------------------------------------------
da, db = dsmod.Dataset(A), dsmod.Dataset(B)
u = dsmod.Concat([db, da])
nntest.check(len(u) == len(da) + len(db) == 144, "Concat length is the sum of its members (%d)" % len(u))
nntest.check(u.labels.dtype == np.float32 and u.labels.shape == (144, 7)
             and np.array_equal(u.labels[:48], db.labels) and np.array_equal(u.labels[48:], da.labels),
             "Concat labels are the members' labels in the order given")
rows = np.random.default_rng(4).permutation(144)[:40]
want = np.stack([db.image(r) if r < 48 else da.image(r - 48) for r in rows])
nntest.check(np.array_equal(u.images(rows), want), "Concat.images returns each row from its member, in the order given")
nntest.check((u.width, u.height) == (64, 64) and u.root == B + " + " + A, "Concat has the members' frame size and both roots")
try:
    dsmod.Concat([da, dsmod.Dataset(synthetic("D32", 12, 8, size=32))])
    nntest.fail("Concat of 64x64 and 32x32 sets was accepted")
except dsmod.DatasetError as e:
    nntest.check("D32" in str(e) and "32x32" in str(e), "Concat refuses unequal frame sizes naming the set")

# -- the union in training: every batch pairs frames with their own labels, from both sets ----
seen = dict(pending=None, eval=False, train_a=0, train_b=0, mismatched=0)
real_to_tensor, real_l1, real_eval = train.to_tensor, mdl.weighted_l1, train.evaluate


def spy_to_tensor(images):
    seen["pending"] = np.asarray(images)
    return real_to_tensor(images)


def spy_l1(p, y, w):
    imgs, seen["pending"] = seen["pending"], None
    if imgs is not None:   # a batch: (frames, labels); None for the median predictor's score
        flat = (imgs == B_PIXEL).reshape(len(imgs), -1).all(axis=1)
        is_b = y[:, 0].numpy() == B_X
        seen["mismatched"] += int((flat != is_b).sum())
        if not seen["eval"]:
            seen["train_b"] += int(is_b.sum())
            seen["train_a"] += int((~is_b).sum())
    return real_l1(p, y, w)


def spy_eval(*args):
    seen["eval"] = True
    try:
        return real_eval(*args)
    finally:
        seen["eval"] = False


full = os.path.join(work, "full")
train.to_tensor, mdl.weighted_l1, train.evaluate = spy_to_tensor, spy_l1, spy_eval
try:
    rc = train.main(["--data", B, "--data", A, "--run", full] + common)
finally:
    train.to_tensor, mdl.weighted_l1, train.evaluate = real_to_tensor, real_l1, real_eval
nntest.check(rc == 0, "train.py --data B --data A runs")
hist = json.load(open(os.path.join(full, "history.json")))
nntest.check(hist["train_frames"] + hist["val_frames"] == 144 and hist["val_frames"] == 14,
             "it trains on the union: %d + %d validation frames = 48 + 96" % (hist["train_frames"], hist["val_frames"]))
nntest.check(hist["data"] == [os.path.abspath(B), os.path.abspath(A)], "history.json lists both dataset paths")
nntest.check(seen["mismatched"] == 0, "every frame is paired with its own label (images from the right member)")
nntest.check(seen["train_b"] == 48 and seen["train_a"] == 82,
             "training drew all 48 rows of B and 82 of A (the last 14 of A validate)")

# -- --resume on two sets ----------------------------------------------------------------------
part = os.path.join(work, "part")
two = ["--data", B, "--data", A]
nntest.py("train.py", "--run", part, "--max-steps", "3", *two, *common)
r = nntest.py("train.py", "--run", part, "--resume", *two, *common)
nntest.check("resuming" in r.stdout and "batch 3" in r.stdout, "--resume continues a two-set run from batch 3")
a, b = torch.load(os.path.join(full, "checkpoint.pt")), torch.load(os.path.join(part, "checkpoint.pt"))
nntest.check(a["step"] == b["step"] == 9 and all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"]),
             "the resumed two-set run ends with the uninterrupted run's weights")
_, err = train_here("--run", part, "--resume", "--data", A, *common, expect_rc=1)
nntest.check("checkpoint trained on 130 frames" in err, "--resume with other --data is refused (frame count)")

# -- --init ------------------------------------------------------------------------------------
first = os.path.join(work, "first")
nntest.py("train.py", "--run", first, "--data", A, *common)
h1 = json.load(open(os.path.join(first, "history.json")))
nntest.check(h1["data"] == os.path.abspath(A) and h1["init"] is None, "one --data is still recorded as a string")
v1 = h1["epochs"][0]["val_loss"]
best = os.path.join(first, "best.pt")
ft = os.path.join(work, "ft")
r = nntest.py("train.py", "--run", ft, "--data", A, "--init", best, *common)
h2 = json.load(open(os.path.join(ft, "history.json")))
nntest.check(abs(h2["initial_val_loss"] - v1) <= 1e-6 * v1 and abs(h1["initial_val_loss"] - v1) > 1e-4 * v1,
             "--init loads the weights: first validation loss %.7f = the init run's final %.7f (fresh start: %.7f)"
             % (h2["initial_val_loss"], v1, h1["initial_val_loss"]))
nntest.check(h2["init"] == os.path.abspath(best), "history.json records the --init checkpoint")
c2 = torch.load(os.path.join(ft, "checkpoint.pt"))
adam_steps = {int(s["step"]) for s in c2["optimizer"]["state"].values()}
nntest.check(c2["epoch"] == 1 and c2["step"] == 6 and adam_steps == {6},
             "--init starts at epoch 0, step 0 with a fresh optimiser (6 steps after one epoch, Adam step 6)")

src = torch.load(best)


def bad_init(tag, change, expect):
    ck = dict(src)
    change(ck)
    path = os.path.join(work, "bad_%s.pt" % tag)
    torch.save(ck, path)
    _, err = train_here("--run", os.path.join(work, "r_" + tag), "--data", A, "--init", path, *common, expect_rc=1)
    nntest.check("--init" in err and expect in err, "--init refuses a checkpoint with another %s: %s"
                 % (tag, err.strip().splitlines()[-1]))


def other_topology(ck):
    t = mdl.Topology.from_dict(ck["topology"]).as_dict()
    t["towers"][0]["layers"][0]["out_channels"] += 1
    ck["topology"] = t


bad_init("arch", lambda ck: ck.update(arch="pilotnet"), "arch 'pilotnet'")
bad_init("label_frame", lambda ck: ck.update(label_frame="heading"), "label_frame 'heading'")
bad_init("preset", lambda ck: ck.update(topology=dict(ck["topology"], preset="h7")), "preset 'h7'")
bad_init("topology", other_topology, "topology")
_, err = train_here("--run", os.path.join(work, "r_none"), "--data", A, "--init", os.path.join(work, "none.pt"),
                    *common, expect_rc=1)
nntest.check("no such file" in err, "--init with a missing file is an error")
junk = os.path.join(work, "junk.pt")
open(junk, "wb").write(b"not a checkpoint\n")
_, err = train_here("--run", os.path.join(work, "r_junk"), "--data", A, "--init", junk, *common, expect_rc=1)
nntest.check("not a train.py checkpoint" in err, "--init with a file that is not a checkpoint is an error")
_, err = train_here("--run", ft, "--data", A, "--init", best, "--resume", *common, expect_rc=2)
nntest.check("--init and --resume" in err, "--init with --resume is refused")

# -- label frames and frame sizes ---------------------------------------------------------------
C = with_yaw(A, "C_yaw")
_, err = train_here("--run", os.path.join(work, "r_mix"), "--data", A, "--data", C, *common, expect_rc=1)
print(err.strip())
nntest.check("different label frames" in err and C + " -> heading" in err and A + " -> world" in err,
             "a set with yaw_deg (heading) and one without (world) are refused naming both")
out, _ = train_here("--run", os.path.join(work, "r_world"), "--data", A, "--data", C, "--labels", "world",
                    "--max-steps", "1", *common)
nntest.check("labels: world frame" in out, "--labels world trains them together")
D = os.path.join(work, "D32")
_, err = train_here("--run", os.path.join(work, "r_size"), "--data", A, "--data", D, *common, expect_rc=1)
nntest.check(D in err and "32x32" in err, "a set whose frames are not the preset's size is refused naming it")

shutil.rmtree(work)
print("PASS")
