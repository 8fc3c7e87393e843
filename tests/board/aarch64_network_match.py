#!/usr/bin/python3
"""The network on the aarch64 image gives bit-identical outputs to x86's on the same frames.

Flies a short autonomous forest flight with canopy run --board linux-aarch64 (canopy-linux under
qemu-aarch64-static, its --network-log CSV and --frames-dir frames), then runs the x86 engine
(mtrl-infer, optimised int8 kernels) on every frame the aarch64 network was handed and compares
the seven outputs row by row (network_match.py).
Exit 77 (skip) naming what is missing when qemu-aarch64-static or the aarch64 image is absent."""
import os

import network_match

MIN_INFERENCES = 10   # 5 s in autonomous mode at the 10 Hz network slot: ~50
RUN_TIMEOUT_S = 120

network_match.run(__doc__, board="linux-aarch64", emulator="qemu-aarch64-static",
                  emulator_package="qemu-user-static", image_ready=lambda p: os.access(p, os.X_OK),
                  build_target="canopy-linux", image_env="CANOPY_LINUX", min_rows=MIN_INFERENCES,
                  timeout_s=RUN_TIMEOUT_S, run_args=["--speed", "realtime"], names=("aarch64", "x86"))
