#!/usr/bin/python3
"""Throughput of the camera link through QEMU's netduinoplus2 USART3 (what a HIL run, with the
simulator playing the co-processor, can get): builds bench/frame_link/qemu_rx_main.cpp for the
M4, boots it with USART3 on a loopback TCP socket, sends 4 encoded 64x64 frames as fast as the
socket takes them and times until the board has accepted all 4.
--check (the ctest board_frame_link_qemu_usart3): 2 good frames with a corrupt one between
them; passes when the board accepts the 2 and refuses the 1. Exit 77 (skip) when
arm-none-eabi-g++ or qemu-system-arm is missing.
  bench/frame_link/qemu_link_rate.py WORK_DIR [--icount N] [--check]"""
import argparse, os, socket, subprocess, sys, time

from m4_bench import build, frame, missing_tool, wait_line

FRAMES = 4
ACCEPT_TIMEOUT_S = 90


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("work")
    ap.add_argument("--icount", type=int, default=None, help="QEMU -icount shift (default: off)")
    ap.add_argument("--check", action="store_true", help="good, corrupt, good: 2 accepted, 1 refused")
    a = ap.parse_args()
    skip = missing_tool()
    if skip:
        print(skip)
        return 77
    good = 2 if a.check else FRAMES
    os.makedirs(a.work, exist_ok=True)
    elf = os.path.join(a.work, "frame_rx.elf")
    build(elf, "qemu_rx_main.cpp", ["drivers/stm32_frame_uart/stm32_frame_uart.cpp"], ["-DFRAMES=%d" % good])
    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    port = lsock.getsockname()[1]
    lsock.close()
    out = os.path.join(a.work, "uart1.txt")
    cmd = ["qemu-system-arm", "-M", "netduinoplus2", "-nographic", "-monitor", "none",
           "-serial", "file:" + out, "-serial", "null",
           "-serial", "tcp:127.0.0.1:%d,server=on,wait=on" % port, "-kernel", elf]
    if a.icount is not None:
        cmd[1:1] = ["-icount", "shift=%d" % a.icount]
    q = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        s = None
        for _ in range(100):
            try:
                s = socket.create_connection(("127.0.0.1", port))
                break
            except OSError:
                time.sleep(0.05)
        if s is None:
            sys.exit("QEMU did not open the USART3 socket")
        deadline = time.time() + 10
        while b"FRAMERX ready" not in open(out, "rb").read():
            if time.time() > deadline:
                sys.exit("the M4 program did not start")
            time.sleep(0.01)
        frames = [frame(k + 1, 100000 * (k + 1)) for k in range(good)]
        if a.check:
            bad = bytearray(frame(9, 0))
            bad[5000] ^= 0x04   # one flipped payload bit
            frames.insert(1, bytes(bad))
        data = b"".join(frames)
        t0 = time.time()
        s.sendall(data)
        line = wait_line(out, "FRAMERX accepted", ACCEPT_TIMEOUT_S, "not all frames accepted")
        dt = time.time() - t0
        fields = line.split()
        accepted, dropped = int(fields[2], 16), int(fields[4], 16)
        print("QEMU %s: %d frames (%d bytes) through USART3 in %.2f s wall: %.0f bytes/s, %.1f frames/s; "
              "accepted %d, dropped %d" % ("-icount shift=%d" % a.icount if a.icount is not None else "no icount",
                                           len(frames), len(data), dt, len(data) / dt, len(frames) / dt,
                                           accepted, dropped))
        s.close()
        want_dropped = 1 if a.check else 0
        if accepted != good or dropped != want_dropped:
            print("FAIL: expected %d accepted and %d refused" % (good, want_dropped))
            return 1
        return 0
    finally:
        q.kill()
        q.wait()


if __name__ == "__main__":
    sys.exit(main())
