#!/usr/bin/python3
"""Runs the linux-aarch64 build's ctest (unit tests under qemu-aarch64-static) from the host
suite. Exit 77 (skip) when that build or qemu-aarch64-static is missing."""
import argparse
import os
import shutil
import subprocess
import sys

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--build", required=True)
a = ap.parse_args()
if not os.path.exists(os.path.join(a.build, "CTestTestfile.cmake")):
    print("SKIP: %s not configured (cmake --preset linux-aarch64 && cmake --build --preset linux-aarch64)" % a.build)
    sys.exit(77)
if shutil.which("qemu-aarch64-static") is None:
    print("SKIP: qemu-aarch64-static not found (Debian package qemu-user-static)")
    sys.exit(77)
r = subprocess.run(["ctest", "--test-dir", a.build, "--output-on-failure", "-j2"])
sys.exit(0 if r.returncode == 0 else 1)
