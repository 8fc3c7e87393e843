"""Shared helpers for the tests/nn_train scripts (run by ctest through /usr/bin/python3)."""

import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
TRAIN = os.path.join(REPO, "nn", "train")
SKIP = 77  # ctest SKIP_RETURN_CODE
sys.path.insert(0, TRAIN)


def need_torch():
    """Exits with the skip code, naming the package, when PyTorch is not importable."""
    try:
        import torch  # noqa: F401
    except ImportError as e:
        print("SKIPPED: PyTorch not importable (%s); install the Debian package python3-torch" % e)
        sys.exit(SKIP)
    try:
        import numpy  # noqa: F401
    except ImportError as e:
        print("SKIPPED: numpy not importable (%s); install the Debian package python3-numpy" % e)
        sys.exit(SKIP)


def need_tool(path, name):
    if not path or not os.path.isfile(path) or not os.access(path, os.X_OK):
        print("SKIPPED: %s not built (expected at %r)" % (name, path))
        sys.exit(SKIP)


def workdir(tag):
    return tempfile.mkdtemp(prefix="nn_train_%s_" % tag)


def run(cmd, expect_rc=0, timeout=120):
    """Runs cmd, prints it; fails the test when the exit status is not expect_rc."""
    print("$ " + " ".join(cmd), flush=True)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if expect_rc is not None and r.returncode != expect_rc:
        print(r.stdout)
        print(r.stderr)
        fail("exit status %d, expected %d: %s" % (r.returncode, expect_rc, " ".join(cmd)))
    return r


def py(script, *args, expect_rc=0, timeout=120):
    return run([sys.executable, os.path.join(TRAIN, script)] + list(args), expect_rc, timeout)


def fail(msg):
    print("FAIL: " + msg, flush=True)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)
    print("ok: " + msg, flush=True)


def train_here(*args, expect_rc=0):
    """train.main(args) in this process (no second torch import: refusals run in milliseconds);
    returns (stdout, stderr) and fails the test when the exit status is not expect_rc."""
    import contextlib
    import io
    import train
    print("$ train.py " + " ".join(args), flush=True)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = train.main(list(args))
        except SystemExit as e:   # argparse errors
            rc = e.code
    if rc != expect_rc:
        print(out.getvalue())
        print(err.getvalue())
        fail("exit status %r, expected %d" % (rc, expect_rc))
    return out.getvalue(), err.getvalue()
