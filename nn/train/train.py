#!/usr/bin/python3
"""Train the MTRL network (paper loss, Adam 1e-4) on a dataset in the docs/dataset.md format.

  /usr/bin/python3 nn/train/train.py --data DIR [--data DIR2 ...] --run RUNDIR [--val DIR]
      [--preset f405] [--epochs E] [--max-frames N] [--batch 16] [--threads 2] [--ckpt-every 200]
      [--resume | --init CHECKPOINT] [--export float.mtrl] [--arch mtrl|pilotnet]
      [--labels auto|heading|world] [--augment none|photometric|hue]

Several --data folders are trained as one set, their union in the order given (the default
validation split is the last 10% of that union); each gets its label frame separately, and all
must resolve to the same frame. --init starts from the weights of an earlier run's best.pt or
checkpoint.pt (same preset, arch, label frame, topology) with a fresh optimiser at epoch 0, the
heads left as loaded (fine-tuning, e.g. DAgger rounds).

--labels heading (the default, "auto", for data with a yaw_deg column such as canopy-collect's)
trains on the motion in the vehicle's heading frame (nn/train/labels.py); world keeps the
dataset's NED labels. --arch pilotnet trains the single-tower comparator (model.PilotNet).
--augment photometric changes each training frame's exposure, white balance and contrast (and
permutes the channels of some, makes some grey) before the step; --augment hue only permutes
and greys; labels, validation and test frames are left as they are.

RUNDIR receives checkpoint.pt (every --ckpt-every steps and at each epoch end, written
atomically), best.pt (the epoch-end checkpoint with the lowest validation loss so far),
history.json (per-epoch train/validation loss, time) and, with --export, the float model file
(of the last epoch). --resume continues from RUNDIR/checkpoint.pt exactly where it stopped (same
epoch, same batch order); a stopped run loses at most --ckpt-every steps.

Under torchrun (torch.distributed: WORLD_SIZE, RANK, LOCAL_RANK set) the same command trains on
several processes, nodes too (docs/scale.md):

  torchrun --nnodes 1 --nproc_per_node 2 --rdzv_backend c10d --rdzv_endpoint HOST:PORT \
      nn/train/train.py --data DIR --run RUNDIR ...

with DistributedDataParallel over gloo (CPU) or nccl (one GPU per process when CUDA is there).
--batch stays the global batch: each optimiser step takes the same global batch a single process
takes (the (seed, epoch) order), process r of W training on rows r, r+W, ... of it, as
DistributedSampler splits a dataset, the loss weighted so the averaged gradient is the global
batch's; the rotation tower's dropout draws its mask for the whole global batch from the same
generator state on every process and keeps its own rows. So W processes train the single
process's run up to float summation order, and a checkpoint (global batch index, one optimiser,
one generator state) resumes with any number of processes. Only rank 0 writes checkpoints,
history and logs.
"""

import argparse
import json
import math
import os
import shutil
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import augment as aug    # noqa: E402
import dataset as dsmod  # noqa: E402
import labels as lab     # noqa: E402
import model as mdl      # noqa: E402
import splits as spl     # noqa: E402

CHECKPOINT = "checkpoint.pt"
RDZV_TIMEOUT_S = 1800      # a collective waits at most this long for the other processes
BEST = "best.pt"           # copy of the epoch-end checkpoint with the lowest validation loss
HISTORY = "history.json"
DEFAULT_VAL_FRACTION = 0.1
PROGRESS_PERIOD_S = 10.0   # a progress line at most this often (plain text, one per line)


class Progress:
    """Plain-text progress bar: one line per update, safe for logs and pipes."""

    def __init__(self, label, total, period=PROGRESS_PERIOD_S, start=0):
        self.label, self.total, self.period = label, max(total, 1), period
        self.t0 = time.time()
        self.start = start
        self.last = 0.0

    def update(self, done, extra="", force=False):
        now = time.time()
        if not force and now - self.last < self.period:
            return
        self.last = now
        frac = min(done / self.total, 1.0)
        rate = (done - self.start) / max(now - self.t0, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        eta_s = "%dm%02ds" % divmod(int(eta), 60) if math.isfinite(eta) else "?"
        log("%s [%-25s] %3d%% %d/%d %s %.0f/s eta %s" % (
            self.label, "#" * int(25 * frac), int(100 * frac), done, self.total, extra, rate, eta_s), flush=True)


def batches(order, batch):
    return [order[i:i + batch] for i in range(0, len(order), batch)]


def epoch_order(n, seed, epoch):
    """Batch order of an epoch depends only on (seed, epoch), so a resumed run replays it."""
    return np.random.default_rng([seed, epoch]).permutation(n)


def to_tensor(images):
    return torch.from_numpy(np.ascontiguousarray(images))


class Dist:
    """This process's place in a torchrun job (rank 0 of 1 without one) and the collectives the
    training loop needs."""

    def __init__(self):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.on = "WORLD_SIZE" in os.environ   # under torchrun, even with one process
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = torch.device("cpu")
        self.backend = None

    def start(self):
        if not self.on:
            return
        import datetime
        import torch.distributed as dist
        self.backend = "nccl" if torch.cuda.is_available() else "gloo"
        if self.backend == "nccl":
            torch.cuda.set_device(self.local_rank)
            self.device = torch.device("cuda", self.local_rank)
        dist.init_process_group(self.backend, timeout=datetime.timedelta(seconds=RDZV_TIMEOUT_S))

    def stop(self):
        if self.on:
            import torch.distributed as dist
            if dist.is_initialized():
                dist.destroy_process_group()

    def sum(self, values):
        """Element-wise sum over the processes of a list of floats (the list itself without torchrun)."""
        if not self.on:
            return list(values)
        import torch.distributed as dist
        t = torch.tensor(list(values), dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return t.cpu().tolist()

    def mine(self, rows):
        """This process's rows of a global batch (every world-th from its rank)."""
        return rows[self.rank::self.world]


DIST = Dist()


def log(*args, **kwargs):
    """print() on rank 0 only: one log, one progress bar, whatever the number of processes."""
    if DIST.rank == 0:
        print(*args, **kwargs)


class GlobalBatchDropout(torch.nn.Module):
    """nn.Dropout whose mask is drawn for the whole global batch (rows n) and cut to this process's
    rows: every process draws from the same generator state, so the masks are the ones a single
    process draws (x * bernoulli(1-p) / (1-p), bit for bit nn.Dropout's on the CPU)."""

    def __init__(self, p):
        super().__init__()
        self.p = p
        self.n = None
        self.rows = None

    def forward(self, x):
        if not self.training or self.p == 0.0:
            return x
        n = self.n if self.n is not None else x.shape[0]
        mask = torch.empty((n,) + tuple(x.shape[1:]), dtype=x.dtype, device=x.device).bernoulli_(1.0 - self.p).div_(1.0 - self.p)
        return x * (mask if self.rows is None else mask[self.rows])


def global_batch_dropouts(net):
    """Replaces the network's nn.Dropout modules by GlobalBatchDropout; returns them."""
    out = []
    for mod in list(net.modules()):
        for name, child in list(mod.named_children()):
            if isinstance(child, torch.nn.Dropout):
                d = GlobalBatchDropout(child.p)
                setattr(mod, name, d)
                out.append(d)
    return out


def evaluate_dist(net, data, rows, weights, batch):
    """evaluate() over this process's share of rows, summed over the processes."""
    net.eval()
    total = 0.0
    abs_err = torch.zeros(len(weights), dtype=torch.float64)
    mine = DIST.mine(rows)
    with torch.no_grad():
        for b in batches(mine, batch):
            x = to_tensor(data.images(b)).to(DIST.device)
            y = torch.from_numpy(data.labels[b]).to(DIST.device)
            p = net(x)
            total += float(((p - y).abs() * weights).sum())
            abs_err += (p - y).abs().sum(dim=0).double().cpu()
    net.train()
    sums = DIST.sum([total, float(len(mine))] + abs_err.tolist())
    n = max(sums[1], 1.0)
    return sums[0] / n, [v / n for v in sums[2:]]


def evaluate(net, data, rows, weights, batch):
    """Returns (weighted-L1 loss, per-output mean absolute error) over rows."""
    net.eval()
    total, n = 0.0, 0
    abs_err = torch.zeros(len(weights), dtype=torch.float64)
    with torch.no_grad():
        for b in batches(rows, batch):
            x = to_tensor(data.images(b))
            y = torch.from_numpy(data.labels[b])
            p = net(x)
            total += float(mdl.weighted_l1(p, y, weights)) * len(b)
            abs_err += (p - y).abs().sum(dim=0).double()
            n += len(b)
    net.train()
    return total / max(n, 1), (abs_err / max(n, 1)).tolist()


def save_atomic(obj, path):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def write_history(run, hist):
    tmp = os.path.join(run, HISTORY + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(hist, f, indent=2)
        f.write("\n")
    os.replace(tmp, os.path.join(run, HISTORY))


def training_label_frame(frame, sets):
    """Applies --labels to every training set (each resolved on its own) and returns the frame;
    raises LabelFrameError naming the datasets when they resolve to different frames."""
    used = []
    for d in sets:
        r = lab.resolve(frame, d)
        used.append("heading" if r == "heading-stored" else r)
    if len(set(used)) > 1:
        why = {"heading": "has yaw_deg or stored heading labels", "world": "no yaw_deg column"}
        raise lab.LabelFrameError(
            "--data sets resolve to different label frames (--labels %s): %s; train them in one frame "
            "(e.g. --labels world, or give every set a yaw_deg column)" % (
                frame, "; ".join("%s -> %s (%s)" % (d.root, u, why[u]) for d, u in zip(sets, used))))
    for d in sets:
        lab.apply(frame, d)
    return used[0]


class InitError(Exception):
    pass


def load_init(path, topo, arch, label_frame):
    """Reads an earlier run's checkpoint for --init; raises InitError unless its preset, arch,
    label frame and topology are this run's."""
    if not os.path.isfile(path):
        raise InitError("no such file")
    try:
        ck = torch.load(path, map_location="cpu")
    except Exception as e:  # torch.load raises many kinds (pickle, zip, EOF) on a file that is not a checkpoint
        raise InitError("not a train.py checkpoint (%s: %s)" % (type(e).__name__, e))
    if not isinstance(ck, dict) or "model" not in ck or "topology" not in ck:
        raise InitError("not a train.py checkpoint (no model weights and topology)")
    try:
        was = mdl.Topology.from_dict(ck["topology"])
    except (KeyError, TypeError, ValueError) as e:
        raise InitError("checkpoint topology unreadable (%s)" % e)
    if was.preset != topo.preset:
        raise InitError("checkpoint is preset %r, this run %r" % (was.preset, topo.preset))
    for key, now in (("arch", arch), ("label_frame", label_frame)):
        had = ck.get(key, dict(arch="mtrl", label_frame="world")[key])
        if had != now:
            raise InitError("checkpoint has %s %r, this run %r" % (key, had, now))
    a, b = was.as_dict(), topo.as_dict()
    a.pop("source", None)
    b.pop("source", None)
    if a != b:
        diff = [k for k in sorted(b) if a.get(k) != b.get(k)]
        raise InitError("checkpoint topology (from %s) differs from this run's preset %s (from %s) in %s" % (
            was.source, topo.preset, topo.source, ", ".join(diff)))
    return ck


def main(argv=None):
    ap = argparse.ArgumentParser(description="Train the MTRL network (docs/nn.md, Training).")
    ap.add_argument("--data", required=True, action="append",
                    help="training dataset folder (docs/dataset.md); repeatable: the union is trained")
    ap.add_argument("--val", help="validation dataset folder; default: the last 10%% of --data")
    ap.add_argument("--test", action="append", default=[],
                    help="extra held-out dataset evaluated after each epoch (repeatable; recorded in history.json, never used for best.pt)")
    ap.add_argument("--run", required=True, help="run folder: checkpoint.pt, history.json")
    ap.add_argument("--preset", default="f405")
    ap.add_argument("--arch", default="mtrl", choices=mdl.ARCHS,
                    help="mtrl: the paper's two towers (default); pilotnet: one shared trunk, 7 outputs")
    ap.add_argument("--labels", default="auto", choices=("auto",) + lab.FRAMES,
                    help="label frame: heading (x forward, y right, q without the heading at k), world "
                         "(the dataset's NED labels) or auto (default: heading when the data has yaw_deg)")
    ap.add_argument("--describe", help="mtrl-describe binary or its --json output (default: nn/model/presets.json)")
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--max-frames", type=int, default=0, help="use at most N training frames (0: all)")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=mdl.LEARNING_RATE)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--ckpt-every", type=int, default=200, help="checkpoint every N optimiser steps")
    ap.add_argument("--max-steps", type=int, default=0, help="stop (after a checkpoint) once N steps were run in this invocation (0: no limit)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--resume", action="store_true", help="continue from RUN/checkpoint.pt")
    ap.add_argument("--init", metavar="CHECKPOINT",
                    help="start from this earlier run's weights (best.pt/checkpoint.pt): fresh optimiser, epoch 0")
    ap.add_argument("--augment", default="none", choices=aug.MODES,
                    help="photometric: random exposure, white balance, contrast, channel order and grey per training "
                         "frame; hue: channel order and grey only (augment.py)")
    ap.add_argument("--export", help="write the float model file here when training ends")
    ap.add_argument("--progress-period", type=float, default=PROGRESS_PERIOD_S)
    a = ap.parse_args(argv)
    for name in ("epochs", "batch", "threads", "ckpt_every"):
        if getattr(a, name) < 1:
            ap.error("--%s must be >= 1" % name.replace("_", "-"))
    if a.max_frames < 0 or a.max_steps < 0:
        ap.error("--max-frames and --max-steps must be >= 0")
    if a.init and a.resume:
        ap.error("--init and --resume exclude each other (--resume continues RUN/checkpoint.pt, "
                 "--init starts a new run from another run's weights)")

    DIST.start()
    try:
        return train(a)
    finally:
        DIST.stop()


def train(a):
    if a.batch < DIST.world:
        log("error: --batch %d is smaller than the %d processes (it is the global batch)" % (a.batch, DIST.world), file=sys.stderr)
        return 1
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    os.makedirs(a.run, exist_ok=True)
    ckpt_path = os.path.join(a.run, CHECKPOINT)

    try:
        train_sets = [dsmod.Dataset(d) for d in a.data]
        val_ds = dsmod.Dataset(a.val) if a.val else None
        test_ds = [dsmod.Dataset(t) for t in a.test]
    except dsmod.DatasetError as e:
        log("error: %s" % e, file=sys.stderr)
        return 1
    # World seed splits (sitl/splits): train on train worlds, validate on train or validation
    # worlds, never look at test worlds (they are for Table 1 only).
    try:
        ranges = spl.load()
        for d in train_sets:
            spl.check(d.root, d.manifest, ("train",), "--data", ranges)
        for d in ([val_ds] if val_ds is not None else []) + test_ds:
            spl.check(d.root, d.manifest, ("train", "validation"), "--val/--test", ranges)
    except spl.SplitError as e:
        log("error: %s" % e, file=sys.stderr)
        return 1
    try:
        label_frame = training_label_frame(a.labels, train_sets)
        if val_ds is not None:
            lab.apply(label_frame, val_ds)   # validation in the training labels' frame
        for t in test_ds:
            lab.apply(label_frame, t)
    except lab.LabelFrameError as e:
        log("error: %s" % e, file=sys.stderr)
        return 1
    log("labels: %s frame" % label_frame, flush=True)

    ckpt = None
    if a.resume:
        if not os.path.isfile(ckpt_path):
            log("error: --resume: no checkpoint at %s" % ckpt_path, file=sys.stderr)
            return 1
        ckpt = torch.load(ckpt_path, map_location="cpu")
        topo = mdl.Topology.from_dict(ckpt["topology"])
        if topo.preset != a.preset:
            log("error: --resume: checkpoint is preset %r, --preset says %r" % (topo.preset, a.preset), file=sys.stderr)
            return 1
        for key, now in (("arch", a.arch), ("label_frame", label_frame)):
            was = ckpt.get(key, dict(arch="mtrl", label_frame="world")[key])
            if was != now:
                log("error: --resume: checkpoint has %s %r, this run %r" % (key, was, now), file=sys.stderr)
                return 1
    else:
        try:
            topo = mdl.load_topology(a.preset, a.describe)
        except (mdl.TopologyError, OSError) as e:
            log("error: %s" % e, file=sys.stderr)
            return 1
    h, w, _ = topo.input_shape
    for d in train_sets + [val_ds] + test_ds:
        if d is not None and (d.height, d.width) != (h, w):
            log("error: %s has %dx%d frames; preset %s takes %dx%d" % (d.root, d.width, d.height, topo.preset, w, h), file=sys.stderr)
            return 1
    train_ds = train_sets[0] if len(train_sets) == 1 else dsmod.Concat(train_sets)
    data_paths = [os.path.abspath(d) for d in a.data]

    init = None
    if a.init:
        try:
            init = load_init(a.init, topo, a.arch, label_frame)
        except InitError as e:
            log("error: --init %s: %s" % (a.init, e), file=sys.stderr)
            return 1

    n_all = len(train_ds)
    if val_ds is None:
        n_val = max(1, int(round(n_all * DEFAULT_VAL_FRACTION)))
        if n_all - n_val < 1:
            log("error: %s: %d frame(s) is too few to hold out a validation split; pass --val" % (train_ds.root, n_all), file=sys.stderr)
            return 1
        train_rows = np.arange(n_all - n_val)
        val_data, val_rows = train_ds, np.arange(n_all - n_val, n_all)
    else:
        train_rows = np.arange(n_all)
        val_data, val_rows = val_ds, np.arange(len(val_ds))
    if a.max_frames:
        train_rows = train_rows[:a.max_frames]
    n_train = len(train_rows)

    try:
        net = mdl.build(a.arch, topo)
    except mdl.TopologyError as e:
        log("error: %s" % e, file=sys.stderr)
        return 1
    dropouts = global_batch_dropouts(net)
    net.to(DIST.device)
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    weights = mdl.loss_weights(topo.output_names).to(DIST.device)
    ev = evaluate_dist if DIST.on else evaluate
    if ckpt:
        net.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        torch.set_rng_state(ckpt["torch_rng"])
        if DIST.device.type == "cuda" and "cuda_rng" in ckpt:
            torch.cuda.set_rng_state(ckpt["cuda_rng"])
        epoch, pos, step, hist = ckpt["epoch"], ckpt["pos"], ckpt["step"], ckpt["history"]
        if ckpt["n_train"] != n_train or ckpt["batch"] != a.batch:
            log("error: --resume: checkpoint trained on %d frames in batches of %d; now %d / %d" % (
                ckpt["n_train"], ckpt["batch"], n_train, a.batch), file=sys.stderr)
            return 1
        if hist.get("augment", "none") != a.augment:
            log("error: --resume: checkpoint trained with --augment %s; now %s" % (hist.get("augment", "none"), a.augment), file=sys.stderr)
            return 1
        log("resuming %s: epoch %d, batch %d, step %d (written by %d process(es), now %d)" % (
            ckpt_path, epoch + 1, pos, step, ckpt.get("world_size", 1), DIST.world), flush=True)
    else:
        if init is not None:
            try:
                net.load_state_dict(init["model"])
            except (RuntimeError, KeyError) as e:
                log("error: --init %s: weights do not fit this network (%s)" % (a.init, e), file=sys.stderr)
                return 1
            log("weights from %s (its epoch %d); fresh optimiser, epoch 0" % (a.init, init.get("epoch", 0)), flush=True)
        else:
            # heads start at the training labels' median: the L1 optimum of a constant predictor
            net.set_head_bias(np.median(train_ds.labels[train_rows], axis=0))
        epoch, pos, step = 0, 0, 0
        hist = dict(preset=topo.preset, arch=a.arch, label_frame=label_frame, topology_source=topo.source, parameters=sum(p.numel() for p in net.parameters()),
                    data=data_paths[0] if len(data_paths) == 1 else data_paths,
                    init=os.path.abspath(a.init) if a.init else None,
                    val=os.path.abspath(a.val) if a.val else None,
                    train_frames=n_train, val_frames=len(val_rows), batch=a.batch, lr=a.lr,
                    threads=a.threads, augment=a.augment, processes=DIST.world, epochs=[], train_seconds=0.0)
        l0, _ = ev(net, val_data, val_rows, weights, 64)
        hist["initial_val_loss"] = l0
        med = torch.from_numpy(np.median(train_ds.labels[train_rows], axis=0)).float()
        yv = torch.from_numpy(val_data.labels[val_rows])
        hist["median_predictor_val_loss"] = float(mdl.weighted_l1(med.expand_as(yv), yv, weights.cpu()))
        log("validation loss before training%s %.5f; a constant (training median) predictor scores %.5f" % (
            " (the --init weights)" if init is not None else "", l0, hist["median_predictor_val_loss"]), flush=True)
    log("%s, preset %s (%s), %d parameters; %d training frames, %d validation frames, batch %d, %d thread(s)" % (
        a.arch, topo.preset, topo.source, sum(p.numel() for p in net.parameters()), n_train, len(val_rows), a.batch, a.threads), flush=True)
    if DIST.on:
        log("torch.distributed: %d process(es), backend %s, device %s; global batch %d" % (
            DIST.world, DIST.backend, DIST.device.type, a.batch), flush=True)
        model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[DIST.local_rank] if DIST.device.type == "cuda" else None)
    else:
        model = net

    def checkpoint():
        if DIST.rank != 0:
            return
        extra = dict(cuda_rng=torch.cuda.get_rng_state()) if DIST.device.type == "cuda" else {}
        save_atomic(dict(model=net.state_dict(), optimizer=opt.state_dict(), torch_rng=torch.get_rng_state(),
                         epoch=epoch, pos=pos, step=step, history=hist, topology=topo.as_dict(),
                         n_train=n_train, batch=a.batch, arch=a.arch, label_frame=label_frame,
                         world_size=DIST.world, **extra), ckpt_path)
        write_history(a.run, hist)

    steps_here = 0
    stopped_early = False
    while epoch < a.epochs:
        order = train_rows[epoch_order(n_train, a.seed, epoch)]
        bl = batches(order, a.batch)
        bar = Progress("epoch %d/%d" % (epoch + 1, a.epochs), n_train, a.progress_period,
                       start=min(pos * a.batch, n_train))
        run_loss, run_n = 0.0, 0
        t_epoch = time.time()
        while pos < len(bl):
            b = bl[pos]
            if DIST.on:
                # This process's rows of the global batch; the loss is scaled so that DDP's average
                # of the processes' gradients is the gradient of the global batch's mean loss.
                mine = np.arange(len(b))[DIST.rank::DIST.world]
                if a.augment == "none":
                    images = train_ds.images(b[mine])
                else:   # the augmentation draws for the whole batch, as a single process does
                    images = aug.apply(a.augment, train_ds.images(b), aug.batch_rng(a.seed, epoch, pos))[mine]
                x = to_tensor(images).to(DIST.device)
                y = torch.from_numpy(train_ds.labels[b[mine]]).to(DIST.device)
                for d in dropouts:
                    d.n, d.rows = len(b), torch.from_numpy(mine).to(DIST.device)
                per = ((model(x) - y).abs() * weights).sum(dim=1)
                loss = per.sum() * (DIST.world / len(b))
                opt.zero_grad()
                loss.backward()
                opt.step()
                lv = DIST.sum([float(per.detach().sum())])[0] / len(b)
            else:
                x = to_tensor(aug.apply(a.augment, train_ds.images(b), aug.batch_rng(a.seed, epoch, pos)))
                y = torch.from_numpy(train_ds.labels[b])
                loss = mdl.weighted_l1(net(x), y, weights)
                opt.zero_grad()
                loss.backward()
                opt.step()
                lv = float(loss)
            if not math.isfinite(lv):
                log("error: training loss became %r at step %d; checkpoint left as it was" % (lv, step), file=sys.stderr)
                return 1
            run_loss += lv * len(b)
            run_n += len(b)
            pos += 1
            step += 1
            steps_here += 1
            done = min(pos * a.batch, n_train)
            bar.update(done, "loss %.5f" % (run_loss / max(run_n, 1)))
            if step % a.ckpt_every == 0:
                hist["train_seconds"] += time.time() - t_epoch
                t_epoch = time.time()
                checkpoint()
            if a.max_steps and steps_here >= a.max_steps:
                stopped_early = True
                break
        hist["train_seconds"] += time.time() - t_epoch
        if stopped_early:
            checkpoint()
            log("stopped after %d step(s) (--max-steps); checkpoint %s (epoch %d, batch %d)" % (
                steps_here, ckpt_path, epoch + 1, pos), flush=True)
            return 0
        bar.update(n_train, "loss %.5f" % (run_loss / max(run_n, 1)), force=True)
        vl, mae = ev(net, val_data, val_rows, weights, 64)
        tests = {}
        for tds in test_ds:
            tl, tm = ev(net, tds, np.arange(len(tds)), weights, 64)
            tests[os.path.basename(os.path.normpath(tds.root))] = dict(loss=tl, mae=dict(zip(topo.output_names, tm)))
        hist["epochs"].append(dict(epoch=epoch + 1, step=step, train_loss_last_pass=run_loss / max(run_n, 1),
                                   val_loss=vl, val_mae=dict(zip(topo.output_names, mae)),
                                   seconds_total=hist["train_seconds"], wall_time=time.time(), tests=tests))
        log("epoch %d: train loss %.5f (frames seen this pass: %d), validation loss %.5f; val MAE %s" % (
            epoch + 1, run_loss / max(run_n, 1), run_n, vl,
            " ".join("%s %.4f" % (k, v) for k, v in zip(topo.output_names, mae))), flush=True)
        for name, t in tests.items():
            log("  held-out %s: loss %.5f; MAE %s" % (name, t["loss"], " ".join("%s %.4f" % kv for kv in t["mae"].items())), flush=True)
        epoch += 1
        pos = 0
        checkpoint()
        if vl < hist.get("best_val_loss", float("inf")):
            hist["best_val_loss"], hist["best_epoch"] = vl, epoch
            if DIST.rank == 0:
                shutil.copyfile(ckpt_path, os.path.join(a.run, BEST))
                write_history(a.run, hist)

    if a.export and DIST.rank == 0:
        import export as exp
        exp.export_model(net.cpu(), a.export)
        log("wrote %s" % a.export, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
