#!/usr/bin/python3
"""Runs the board's size report with budget checking (flash 1 MB, SRAM 128 KB, CCM 64 KB);
exit 77 (skip) when the image or arm-none-eabi-size is missing."""
import argparse
import os
import shutil
import subprocess
import sys

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--elf", required=True)
ap.add_argument("--script", required=True)
ap.add_argument("--flash", type=int, default=1024 * 1024)
ap.add_argument("--sram", type=int, default=128 * 1024)
ap.add_argument("--ccm", type=int, default=64 * 1024)
a = ap.parse_args()
if not os.path.exists(a.elf):
    print("SKIP: %s not built (cmake --preset matekf405 && cmake --build --preset matekf405)" % a.elf)
    sys.exit(77)
size = shutil.which("arm-none-eabi-size")
if size is None:
    print("SKIP: arm-none-eabi-size not found (Debian package binutils-arm-none-eabi)")
    sys.exit(77)
r = subprocess.run(["cmake", "-DELF=" + a.elf, "-DSIZE=" + size, "-DFLASH_BUDGET=%d" % a.flash,
                    "-DSRAM_BUDGET=%d" % a.sram, "-DCCM_BUDGET=%d" % a.ccm, "-DCHECK=ON",
                    "-P", a.script])
sys.exit(0 if r.returncode == 0 else 1)
