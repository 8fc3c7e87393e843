#!/usr/bin/python3
"""Photometric augmentation (nn/train/augment.py, train.py --augment photometric):
- the result keeps shape and dtype, and stays within the pixel range, on frames at 0 and 255;
- it changes frames (exposure both darker and brighter than the input occurs over a batch),
  draws one gain per frame (a flat frame stays flat), permutes the colour channels of about
  PERMUTE_P of frames, and makes about GRAY_P of frames grey (three equal channels) while
  colour frames keep unequal channels;
- the same (seed, epoch, position) gives the same batch, another position another batch;
- "hue" only permutes channels and greys: every pixel keeps its multiset of channel values (or
  their rounded mean), so brightness is as recorded, and its channel order and grey choice per
  frame are photometric mode's;
- "none" returns the frames untouched; wrong dtype/shape and unknown modes are refused;
- train.py --augment photometric trains (history.json records it, the loss is finite and
  validation uses the recorded frames), and --resume with another --augment is refused.
"""

import json
import os

import nntest

nntest.need_torch()
import numpy as np  # noqa: E402
import augment as aug  # noqa: E402

work = nntest.workdir("augment")

# A batch of colourful frames: a gradient in each channel, different per frame.
N = 400
yy, xx = np.mgrid[0:16, 0:16]
frames = np.empty((N, 16, 16, 3), dtype=np.uint8)
for k in range(N):
    frames[k, ..., 0] = (xx * 8 + k) % 200 + 20
    frames[k, ..., 1] = (yy * 6 + 3 * k) % 150 + 40
    frames[k, ..., 2] = 30      # the darkest channel by far, unless the channels are permuted
out = aug.photometric(frames, aug.batch_rng(1, 0, 0))
nntest.check(out.shape == frames.shape and out.dtype == np.uint8, "shape and dtype kept")
nntest.check(not np.array_equal(out, frames), "frames are changed")
ratio = out.reshape(N, -1).astype(float).mean(1) / frames.reshape(N, -1).astype(float).mean(1)
nntest.check(ratio.min() < 0.8 and ratio.max() > 1.25, "exposure both darker and brighter (mean ratio %.2f..%.2f)" % (ratio.min(), ratio.max()))
grey = (out[..., 0] == out[..., 1]).all(axis=(1, 2)) & (out[..., 1] == out[..., 2]).all(axis=(1, 2))
frac = grey.mean()
nntest.check(abs(frac - aug.GRAY_P) < 0.07, "about %.0f %% of frames grey (%.1f %%)" % (100 * aug.GRAY_P, 100 * frac))
nntest.check((out[~grey][..., 0] != out[~grey][..., 2]).any(axis=(1, 2)).all(), "colour frames keep unequal channels")
means = out[~grey].reshape(-1, 256, 3).astype(float).mean(axis=1)
moved = (means[:, 2] > means[:, :2].min(axis=1)).mean()   # gains alone never lift channel 2 that far
expect = aug.PERMUTE_P * 4 / 5                          # 4 of the 5 other orders move channel 2
nntest.check(abs(moved - expect) < 0.1, "channels permuted in about %.0f %% of colour frames (%.1f %%)" % (100 * expect, 100 * moved))

flat = np.full((64, 8, 8, 3), 100, dtype=np.uint8)
f = aug.photometric(flat, aug.batch_rng(2, 0, 0))
nntest.check(all(len(np.unique(f[k, ..., c])) == 1 for k in range(64) for c in range(3)), "one gain per frame: a flat frame stays flat")

ends = np.zeros((200, 4, 4, 3), dtype=np.uint8)
ends[:100] = 255
e = aug.photometric(ends, aug.batch_rng(3, 0, 0)).astype(int)
nntest.check(e.min() >= 0 and e.max() <= 255 and (e[:100] == 255).any() and (e[100:] == 0).all(),
             "white and black frames stay in 0..255 (black stays black, white saturates)")

again = aug.photometric(frames, aug.batch_rng(1, 0, 0))
other = aug.photometric(frames, aug.batch_rng(1, 0, 1))
nntest.check(np.array_equal(out, again), "same seed, epoch and position: same batch")
nntest.check(not np.array_equal(out, other), "another position: another batch")
nntest.check(aug.apply("none", frames, aug.batch_rng(1, 0, 0)) is frames, "none: untouched")

h = aug.apply("hue", frames, aug.batch_rng(1, 0, 0))
h_grey = (h[..., 0] == h[..., 1]).all(axis=(1, 2)) & (h[..., 1] == h[..., 2]).all(axis=(1, 2))
nntest.check(np.array_equal(h_grey, grey), "hue: the same frames grey as in photometric mode")
nntest.check(np.array_equal(np.sort(h[~h_grey], axis=-1), np.sort(frames[~h_grey], axis=-1)),
             "hue: colour frames keep each pixel's channel values (only their order changes)")
nntest.check(np.array_equal(h[h_grey][..., 0], np.rint(frames[h_grey].astype(np.float32).mean(axis=-1)).astype(np.uint8)),
             "hue: grey frames are the rounded channel mean")
h_moved = (h[~h_grey].reshape(-1, 256, 3).astype(float).mean(axis=1)[:, 2] > 30).mean()
nntest.check(abs(h_moved - aug.PERMUTE_P * 4 / 5) < 0.1, "hue: channels permuted in about the same share (%.1f %%)" % (100 * h_moved))

for bad, what in ((frames.astype(np.float32), "float frames"), (frames[..., :2], "two channels"), (frames[0], "no batch axis")):
    try:
        aug.photometric(bad, aug.batch_rng(1, 0, 0))
        nntest.fail("%s accepted" % what)
    except ValueError as ex:
        nntest.check("uint8 (n, H, W, 3)" in str(ex), "%s refused: %s" % (what, ex))
try:
    aug.apply("mirror", frames, aug.batch_rng(1, 0, 0))
    nntest.fail("unknown mode accepted")
except ValueError as ex:
    nntest.check("photometric" in str(ex), "unknown mode refused naming the choices: %s" % ex)


train_here = nntest.train_here


data = os.path.join(work, "synth")
nntest.py("make_synthetic.py", "--frames", "64", "--size", "64", "--seed", "4", "--out", data, "--quiet")
run = os.path.join(work, "run")
common = ["--preset", "f405", "--batch", "8", "--threads", "1", "--progress-period", "0"]
train_here("--data", data, "--run", run, "--epochs", "1", "--augment", "photometric", "--max-steps", "3", *common)
h = json.load(open(os.path.join(run, "history.json")))
nntest.check(h["augment"] == "photometric", "history.json records --augment")
o, _ = train_here("--data", data, "--run", run, "--epochs", "1", "--augment", "photometric", "--resume", *common)
h = json.load(open(os.path.join(run, "history.json")))
nntest.check(len(h["epochs"]) == 1 and np.isfinite(h["epochs"][0]["val_loss"]), "augmented epoch ends with a finite validation loss")
_, err = train_here("--data", data, "--run", run, "--epochs", "2", "--resume", *common, expect_rc=1)
nntest.check("--augment photometric; now none" in err, "--resume with another --augment refused: " + err.strip())
_, err = train_here("--data", data, "--run", run, "--augment", "blur", *common, expect_rc=2)
nntest.check("--augment" in err and "blur" in err, "an unknown --augment is refused naming it")
print("OK")
