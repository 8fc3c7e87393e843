#!/usr/bin/python3
"""Throughput of ARM semihosting as the camera link in emulation: builds
bench/frame_link/semihost_rx_main.cpp for the M4, writes N encoded 64x64 frames (this script's
own encoder: zlib's CRC-32) to a host file, boots the program in QEMU netduinoplus2 with
semihosting on and reports the bytes per second of the board's (virtual) time and of wall time.
--check (ctest board_frame_link_qemu_semihost): good, corrupt, good; passes when the board
accepts the 2 and refuses the 1. Exit 77 (skip) when arm-none-eabi-g++ or qemu-system-arm is
missing.
  bench/frame_link/qemu_semihost_rate.py WORK_DIR [--icount N] [--frames N] [--check]"""
import argparse, os, subprocess, sys, time

from m4_bench import build, frame, missing_tool, wait_line

RESULT_TIMEOUT_S = 60


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("work")
    ap.add_argument("--icount", type=int, default=3, help="QEMU -icount shift (default 3, as HIL)")
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--check", action="store_true", help="good, corrupt, good: 2 accepted, 1 refused")
    a = ap.parse_args()
    skip = missing_tool()
    if skip:
        print(skip)
        return 77
    os.makedirs(a.work, exist_ok=True)
    work = os.path.abspath(a.work)
    data_path = os.path.join(work, "frames.bin")
    if a.check:
        bad = bytearray(frame(2, 200000))
        bad[5000] ^= 0x04   # one flipped payload bit
        frames = [frame(1, 100000), bytes(bad), frame(3, 300000)]
        good = 2
    else:
        frames = [frame(k + 1, 100000 * (k + 1)) for k in range(a.frames)]
        good = a.frames
    data = b"".join(frames)
    with open(data_path, "wb") as f:
        f.write(data)
    elf = os.path.join(work, "semihost_rx.elf")
    build(elf, "semihost_rx_main.cpp", ["drivers/stm32/stm32.cpp"], ['-DFRAME_FILE="%s"' % data_path])
    out = os.path.join(work, "uart1.txt")
    if os.path.exists(out):
        os.unlink(out)
    cmd = ["qemu-system-arm", "-M", "netduinoplus2", "-nographic", "-monitor", "none",
           "-semihosting-config", "enable=on,target=native", "-serial", "file:" + out, "-kernel", elf]
    if a.icount is not None:
        cmd[1:1] = ["-icount", "shift=%d,sleep=off" % a.icount]
    t0 = time.time()
    q = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        line = wait_line(out, "SEMIRX", RESULT_TIMEOUT_S, "no result from the M4 program", q)
        wall = time.time() - t0
        f = line.split()
        if f[1] != "accepted":
            sys.exit("the M4 program failed: " + line)
        accepted, taken, dropped, nbytes, board_us = (int(f[i], 16) for i in (2, 4, 6, 8, 10))
        print("QEMU %s, semihosting SYS_READ %d-byte chunks into frame_link::Receiver: %d frames (%d bytes) "
              "in %.3f s of board time: %.0f bytes/s, %.0f frames/s of board time; %.2f s wall incl. boot "
              "(%.0f bytes/s); accepted %d, taken %d, dropped %d"
              % ("-icount shift=%d,sleep=off" % a.icount if a.icount is not None else "no icount", 4096,
                 len(frames), nbytes, board_us * 1e-6, nbytes / max(board_us, 1) * 1e6,
                 len(frames) / max(board_us, 1) * 1e6, wall, nbytes / wall, accepted, taken, dropped))
        want_dropped = 1 if a.check else 0
        if accepted != good or dropped != want_dropped or nbytes != len(data) or taken != good:
            print("FAIL: expected %d accepted and taken, %d refused, %d bytes" % (good, want_dropped, len(data)))
            return 1
        return 0
    finally:
        q.kill()
        q.wait()


if __name__ == "__main__":
    sys.exit(main())
