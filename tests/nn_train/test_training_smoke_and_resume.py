#!/usr/bin/python3
"""Training smoke test: a few hundred synthetic frames, one epoch on the f405 preset.
- the validation loss after the epoch is below the loss before training;
- a run stopped mid-epoch (--max-steps) and continued with --resume ends with exactly the same
  weights, optimiser state and loss history as an uninterrupted run;
- the checkpoint exports to a float model file the Python reader accepts (CRC checked).
"""

import json
import os
import shutil

import nntest

nntest.need_torch()
import torch  # noqa: E402
import export  # noqa: E402

work = nntest.workdir("smoke")
data = os.path.join(work, "data")
nntest.py("make_synthetic.py", "--frames", "320", "--size", "64", "--seed", "21", "--out", data, "--quiet")
common = ["--data", data, "--preset", "f405", "--epochs", "1", "--threads", "1", "--batch", "16",
          "--seed", "3", "--progress-period", "0"]

full = os.path.join(work, "full")
r = nntest.py("train.py", "--run", full, "--ckpt-every", "1000", *common)
nntest.check("epoch 1/1 [" in r.stdout and "%" in r.stdout, "train.py prints a progress bar")
hist = json.load(open(os.path.join(full, "history.json")))
before, after = hist["initial_val_loss"], hist["epochs"][0]["val_loss"]
nntest.check(len(hist["epochs"]) == 1 and after < before,
             "validation loss decreases over one epoch (%.5f -> %.5f)" % (before, after))
nntest.check(hist["best_epoch"] == 1 and os.path.isfile(os.path.join(full, "best.pt")), "best.pt holds the best epoch")
nntest.check(hist["train_frames"] == 288 and hist["val_frames"] == 32, "10% of the frames are held out for validation")

part = os.path.join(work, "part")
r = nntest.py("train.py", "--run", part, "--ckpt-every", "4", "--max-steps", "7", *common)
nntest.check("stopped after 7 step(s)" in r.stdout, "--max-steps stops the run with a checkpoint")
ck = torch.load(os.path.join(part, "checkpoint.pt"))
nntest.check(ck["step"] == 7 and ck["pos"] == 7 and ck["epoch"] == 0, "checkpoint records epoch 0, batch 7")
r = nntest.py("train.py", "--run", part, "--ckpt-every", "4", "--resume", *common)
nntest.check("resuming" in r.stdout and "batch 7" in r.stdout, "--resume continues from batch 7")

a = torch.load(os.path.join(full, "checkpoint.pt"))
b = torch.load(os.path.join(part, "checkpoint.pt"))
same = all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
nntest.check(same and a["step"] == b["step"] == 18, "resumed run ends with the same weights as the uninterrupted one")
sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
nntest.check(all(torch.equal(sa[i]["exp_avg"], sb[i]["exp_avg"]) for i in sa), "and the same Adam state")
ha = json.load(open(os.path.join(full, "history.json")))["epochs"][0]["val_loss"]
hb = json.load(open(os.path.join(part, "history.json")))["epochs"][0]["val_loss"]
nntest.check(ha == hb, "and the same validation loss (%.6f)" % ha)

r = nntest.py("train.py", "--run", os.path.join(work, "none"), "--resume", *common, expect_rc=1)
nntest.check("no checkpoint" in r.stderr, "--resume without a checkpoint is an error, not a fresh start")

out = os.path.join(work, "float.mtrl")
nntest.py("export.py", "--checkpoint", os.path.join(full, "checkpoint.pt"), "--out", out)
header, tensors = export.read_model(out)
nntest.check(header["preset"] == "f405" and header["kind"] == 0 and len(tensors) == 28,
             "exported file is an f405 float model with 28 tensors")
nntest.check(tuple(tensors["rot.conv1.weight"].shape) == (16, 3, 3, 3), "conv weights are OHWI")
shutil.rmtree(work)
print("PASS")
