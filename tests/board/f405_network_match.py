#!/usr/bin/python3
"""The network on the emulated F405 gives the host's int8 outputs on the same frames.

Flies a short autonomous forest flight with canopy run --board matekf405 (the image in
qemu-system-arm -icount shift=3, frames from canopy-sim by semihosting; canopy-hil logs the
board's network outputs and the frames it sent), then runs the host engine (mtrl-infer, the
same int8 model the image embeds) on every frame the board's network was handed and compares
the seven outputs row by row (network_match.py). Also checks the board's own rate-loop late
starts and inference count.
Exit 77 (skip) naming what is missing when qemu-system-arm or the image is absent."""
import json
import os

import network_match

MIN_INFERENCES = 5
RUN_TIMEOUT_S = 900


def board_counts(j, rows):
    """The board's own inference count equals the rows logged."""
    fw = j["firmware"]
    net = fw.get("network", {})
    print("sim %.1f s (autonomous %.1f s), board: %d inferences, %d accepted, rate loop late %d, hil %s"
          % (j["sim_time_s"], j["autonomous_time_s"], net.get("inferences", 0), net.get("accepted", 0),
             fw["rate_loop"]["late"], json.dumps(fw.get("hil", {}))))
    if len(rows) != net.get("inferences", -1):
        print("%d network outputs logged, the board counted %s (want equal)" % (len(rows), net.get("inferences")))
        return False
    return True


network_match.run(__doc__, board="matekf405", emulator="qemu-system-arm", emulator_package="qemu-system-arm",
                  image_ready=os.path.isfile, build_target="canopy_matekf405", image_env="CANOPY_F405_IMAGE",
                  min_rows=MIN_INFERENCES, timeout_s=RUN_TIMEOUT_S, check_run=board_counts)
