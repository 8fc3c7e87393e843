#!/usr/bin/python3
"""train.py and the world seed splits (sitl/splits/splits.json): --data takes train worlds only,
--val and --test take train or validation worlds, and a test world anywhere is refused by name
(the manifest's "world_seeds" [first, last] or relabelled "worlds" ["KIND:SEED", ...]); data
that names no worlds (synthetic) trains as before."""

import json
import os
import shutil

import nntest

nntest.need_torch()
import splits  # noqa: E402

work = nntest.workdir("splits")
base = os.path.join(work, "base")
nntest.py("make_synthetic.py", "--frames", "40", "--size", "64", "--seed", "5", "--out", base, "--quiet")


def dataset(name, **keys):
    d = os.path.join(work, name)
    shutil.copytree(base, d)
    p = os.path.join(d, "dataset.json")
    man = json.load(open(p))
    man.update(keys)
    json.dump(man, open(p, "w"))
    return d


r = splits.load()
nntest.check(r["test"] == (1000, None) and r["train"][0] == 0 and r["validation"][0] == r["train"][1] + 1
             and r["test"][0] == r["validation"][1] + 1, "splits.json: consecutive ranges, test from 1000 up")
train = dataset("train", world_seeds=[3, 7])
val = dataset("val", world_seeds=[600, 601])
test = dataset("test", world_seeds=[1000, 1001])
relab = dataset("relab", worlds=["forest:4", "plain:1002"])
common = ["--preset", "f405", "--epochs", "1", "--threads", "1", "--batch", "8", "--max-steps", "1", "--progress-period", "0"]

nntest.train_here("--data", train, "--val", val, "--run", os.path.join(work, "ok"), *common)
print("ok: train worlds as --data, validation worlds as --val train")
_, err = nntest.train_here("--data", test, "--run", os.path.join(work, "r1"), *common, expect_rc=1)
nntest.check("world 1000 is a test world (1000 and up" in err, "a --data set with a test world is refused naming it: " + err.strip())
_, err = nntest.train_here("--data", val, "--run", os.path.join(work, "r2"), *common, expect_rc=1)
nntest.check("world 600 is a validation world (500-999" in err and "--data takes train (0-499) worlds only" in err,
             "validation worlds are not training data")
_, err = nntest.train_here("--data", train, "--val", relab, "--run", os.path.join(work, "r3"), *common, expect_rc=1)
nntest.check("world 1002 is a test world" in err, "a relabelled --val set with a test world is refused")
_, err = nntest.train_here("--data", train, "--test", test, "--run", os.path.join(work, "r4"), *common, expect_rc=1)
nntest.check("world 1000 is a test world" in err and "--val/--test" in err, "so is a --test set")
bad = dataset("bad", world_seeds=[5])
_, err = nntest.train_here("--data", bad, "--run", os.path.join(work, "r5"), *common, expect_rc=1)
nntest.check("\"world_seeds\" is not [first, last]" in err, "a malformed world_seeds is named")
nntest.train_here("--data", base, "--run", os.path.join(work, "synthetic"), *common)
print("ok: data naming no worlds (synthetic) trains")
shutil.rmtree(work)
print("PASS")
