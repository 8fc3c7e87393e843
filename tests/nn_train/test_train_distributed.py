#!/usr/bin/python3
"""torch.distributed training: nn/train/train.py under torchrun (c10d rendezvous, gloo on the CPU,
DistributedDataParallel) against one plain process with the same global batch, on a few hundred
synthetic frames (the last global batch uneven: 9 rows over 2 processes):
- 2 processes train the single process's run: per-epoch losses within LOSS_RTOL, every final
  weight within WEIGHT_ATOL (the processes sum their gradients in another order, nothing else
  differs: same global batches, same dropout masks);
- only rank 0 writes: one progress bar and one summary in the log, one checkpoint;
- a run stopped by 2 processes (--max-steps) and resumed by 1 (a changed world size) ends with the
  single process's weights within WEIGHT_ATOL;
- a global batch smaller than the processes is refused.
"""

import json
import os
import shutil
import socket
import sys

import nntest

nntest.need_torch()
import torch  # noqa: E402
import torch.distributed as dist  # noqa: E402

if not dist.is_available() or not dist.is_gloo_available():
    print("SKIPPED: this torch has no torch.distributed with gloo (Debian python3-torch has both)")
    sys.exit(nntest.SKIP)

# The processes sum their gradients in another order than one process does (and the conv backward
# runs on other batch sizes), so the runs agree to float rounding, amplified by Adam where a weight's
# gradient is near zero (its update is lr * m / sqrt(v), up to lr = 1e-4 a step whatever the
# gradient's size). Measured here: losses within 1e-7 relative, weights max 4e-5, mean 1e-9..1e-6.
LOSS_RTOL = 1e-5          # relative, per-epoch training and validation loss
WEIGHT_ATOL = 1e-4        # absolute, every weight after the run: one Adam step at lr 1e-4
WEIGHT_MEAN_ATOL = 1e-5   # mean absolute difference per tensor

work = nntest.workdir("dist")
data = os.path.join(work, "data")
nntest.py("make_synthetic.py", "--frames", "320", "--size", "64", "--seed", "21", "--out", data, "--quiet")
common = ["--data", data, "--preset", "f405", "--epochs", "2", "--threads", "1", "--batch", "16", "--max-frames", "281",
          "--seed", "3", "--progress-period", "0", "--ckpt-every", "1000"]


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


# Debian 12's torch 1.13 under Python 3.11 cannot parse torchrun's default --redirects/--tee "0"
# (AttributeError: 'NoneType' object has no attribute 'get'); "1" (stdout to a log, teed to the
# console with a [defaultR]: prefix) parses, and stderr stays the console's.
TORCHRUN_STREAMS = ["--redirects", "1", "--tee", "1"]


def torchrun(nproc, *args, expect_rc=0):
    return nntest.run([sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc_per_node", str(nproc),
                       "--rdzv_backend", "c10d", "--rdzv_endpoint", "127.0.0.1:%d" % free_port(), *TORCHRUN_STREAMS,
                       os.path.join(nntest.TRAIN, "train.py")] + list(args), expect_rc, timeout=300)


def weights(run):
    return torch.load(os.path.join(run, "checkpoint.pt"))["model"]


def max_weight_diff(a, b):
    """Largest absolute difference of any weight, and the largest per-tensor mean difference."""
    return (max(float((a[k] - b[k]).abs().max()) for k in a),
            max(float((a[k] - b[k]).abs().mean()) for k in a))


def close(x, y):
    return abs(x - y) <= LOSS_RTOL * max(abs(x), abs(y))


single = os.path.join(work, "single")
nntest.py("train.py", "--run", single, *common)
dual = os.path.join(work, "dual")
r = torchrun(2, "--run", dual, *common)
nntest.check("torch.distributed: 2 process(es), backend gloo, device cpu; global batch 16" in r.stdout,
             "train.py says it runs on 2 gloo processes")
nntest.check(r.stdout.count("epoch 1: train loss") == 1 and r.stdout.count("epoch 1/2 [") >= 1,
             "only rank 0 logs: one epoch summary, one progress bar")

hs = json.load(open(os.path.join(single, "history.json")))
hd = json.load(open(os.path.join(dual, "history.json")))
nntest.check(hd["processes"] == 2 and hs["processes"] == 1, "history.json records the number of processes")
nntest.check(close(hs["initial_val_loss"], hd["initial_val_loss"]), "same validation loss before training (%.7f, %.7f)" % (
    hs["initial_val_loss"], hd["initial_val_loss"]))
for es, ed in zip(hs["epochs"], hd["epochs"]):
    nntest.check(es["step"] == ed["step"] and close(es["train_loss_last_pass"], ed["train_loss_last_pass"])
                 and close(es["val_loss"], ed["val_loss"]),
                 "epoch %d: same steps (%d) and losses: train %.7f / %.7f, validation %.7f / %.7f (rtol %g)" % (
                     es["epoch"], es["step"], es["train_loss_last_pass"], ed["train_loss_last_pass"], es["val_loss"],
                     ed["val_loss"], LOSS_RTOL))
ws, wd = weights(single), weights(dual)
d, m = max_weight_diff(ws, wd)
nntest.check(d <= WEIGHT_ATOL and m <= WEIGHT_MEAN_ATOL,
             "final weights of 2 processes equal 1 process's: max |diff| %.2e <= %g, per-tensor mean %.2e <= %g" % (
                 d, WEIGHT_ATOL, m, WEIGHT_MEAN_ATOL))
nntest.check(os.path.isfile(os.path.join(dual, "best.pt")) and not [f for f in os.listdir(dual) if f.endswith(".tmp")],
             "rank 0 wrote checkpoint.pt and best.pt, nothing half-written")

# Stopped by 2 processes, resumed by 1: the checkpoint is the global batch index, not a rank's.
part = os.path.join(work, "part")
r = torchrun(2, "--run", part, "--max-steps", "11", *common)
nntest.check("stopped after 11 step(s)" in r.stdout, "2 processes stop after 11 steps with a checkpoint")
r = nntest.py("train.py", "--run", part, "--resume", *common)
nntest.check("written by 2 process(es), now 1" in r.stdout, "the resumed run names the changed world size")
d, m = max_weight_diff(ws, weights(part))
nntest.check(d <= WEIGHT_ATOL and m <= WEIGHT_MEAN_ATOL,
             "2 processes then 1 end with 1 process's weights: max |diff| %.2e, per-tensor mean %.2e" % (d, m))

r = torchrun(2, "--run", os.path.join(work, "tiny"), *[c if c != "16" else "1" for c in common], expect_rc=1)
nntest.check("--batch 1 is smaller than the 2 processes" in r.stderr, "a global batch smaller than the processes is refused")
shutil.rmtree(work)
print("PASS")
