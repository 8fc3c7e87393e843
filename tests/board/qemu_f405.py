#!/usr/bin/python3
"""Boots the MatekF405 image in QEMU (netduinoplus2: STM32F405) and talks to its CLI on
USART1, which QEMU connects to this process's pipes. One check per invocation so each is
its own ctest test. Exit 0 pass, 1 fail, 77 skip (image or QEMU missing).

  qemu_f405.py --qemu qemu-system-arm --elf build/matekf405/.../canopy_matekf405.elf CHECK
  qemu_f405.py ... --transcript    (print the boot and one run of each command)
"""
import argparse
import os
import re
import select
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
import zlib

SKIP = 77
BOOT_TIMEOUT_S = 20.0
REPLY_TIMEOUT_S = 10.0
# QEMU's virtual clock for the M4: 2^3 = 8 ns per instruction, 125 M instructions per second
# (a 168 MHz M4 at 0.8 instructions per cycle: flash wait states, docs/boards.md); sleep=off
# lets idle time pass without waiting for the wall clock.
ICOUNT = "shift=3,sleep=off"
FRAME_W, FRAME_H = 64, 64


def camera_frame(seq, capture_us):
    """One camera co-processor frame (docs/boards.md section 7), packed here independently of
    drivers/frame_link, with zlib's CRC-32."""
    px = bytes((i * 29 + seq * 13) & 0xFF for i in range(FRAME_W * FRAME_H * 3))
    head = b"CFRM" + struct.pack("<BBHHHIQI", 1, 1, FRAME_W, FRAME_H, 0, seq, capture_us, len(px))
    return head + struct.pack("<I", zlib.crc32(head + px)) + px


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Board:
    def __init__(self, qemu, elf, camera=False, icount=False):
        """camera: USART3 (the camera link) on a loopback TCP socket (self.camera); icount:
        QEMU's instruction-counted clock (ICOUNT), so board time stands for the M4's."""
        self.qemu, self.elf = qemu, elf
        cmd = [qemu, "-M", "netduinoplus2", "-nographic", "-monitor", "none", "-kernel", elf]
        if icount:
            cmd += ["-icount", ICOUNT]
        port = None
        if camera:
            port = free_port()
            cmd += ["-serial", "stdio", "-serial", "null",
                    "-serial", "tcp:127.0.0.1:%d,server=on,wait=on" % port]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)
        self.out = b""
        self.camera = None
        for _ in range(200 if camera else 0):
            try:
                self.camera = socket.create_connection(("127.0.0.1", port))
                break
            except OSError:
                time.sleep(0.05)

    def read_until(self, pattern, timeout_s):
        """Reads serial output until the regex matches output since the last mark."""
        rx = re.compile(pattern.encode())
        deadline = time.monotonic() + timeout_s
        while True:
            m = rx.search(self.out)
            if m:
                return m
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                return None
            r, _, _ = select.select([self.proc.stdout], [], [], min(left, 0.2))
            if r:
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                if not chunk:
                    return None
                self.out += chunk

    def mark(self):
        self.out = b""

    def send_line(self, line):
        self.mark()
        # One byte at a time: the USART model holds a single received byte.
        for b in (line + "\r").encode():
            self.proc.stdin.write(bytes([b]))
            self.proc.stdin.flush()
            time.sleep(0.002)

    def command(self, line, expect, timeout_s=REPLY_TIMEOUT_S):
        self.send_line(line)
        return self.read_until(expect, timeout_s)

    def text(self):
        return self.out.decode(errors="replace")

    def close(self):
        if self.camera is not None:
            self.camera.close()
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


def boot(board):
    # The CLI greets with its prompt once the flight core has initialised.
    return board.read_until(r"Canopy CLI .*type 'help'", BOOT_TIMEOUT_S)


def fail(board, why):
    print("FAIL: " + why)
    print("---- serial output ----")
    print(board.text())
    return 1


def check_banner(board):
    if not board.read_until(r"Canopy flight stack on MatekF405 \(STM32F405\)", BOOT_TIMEOUT_S):
        return fail(board, "no boot banner on USART1")
    print("banner seen")
    return 0


def check_clock_fallback(board):
    m = board.read_until(r"clock: (.*); falling back to HSI, sysclk (\d+) Hz", BOOT_TIMEOUT_S)
    if not m:
        return fail(board, "no RCC fallback report (QEMU does not model RCC, HSE must time out)")
    if m.group(2) != b"16000000":
        return fail(board, "fallback sysclk is %s, expected 16000000" % m.group(2).decode())
    print("fallback reported: " + m.group(0).decode())
    return 0


def check_imu_absent(board):
    # netduinoplus2 has nothing on SPI1: the driver must say so and arming must be refused.
    if not board.read_until(r"imu: no IMU answered.*arming is refused", BOOT_TIMEOUT_S):
        return fail(board, "no clear message for the absent IMU")
    if not boot(board):
        return fail(board, "CLI did not start")
    m = board.command("arm", r"(arm refused[^\r\n]*\r?\n|armed)")
    if not m or not m.group(1).startswith(b"arm refused"):
        return fail(board, "arm was not refused without an IMU")
    print("arming refused: " + m.group(1).decode())
    return 0


def check_version(board):
    if not boot(board):
        return fail(board, "CLI did not start")
    m = board.command("version", r"# Canopy ([^\r\n]+)")
    if not m:
        return fail(board, "`version` gave no answer")
    print("version: " + m.group(1).decode())
    return 0


def check_status(board):
    if not boot(board):
        return fail(board, "CLI did not start")
    m = board.command("status", r"board MatekF405[^\r\n]*")
    if not m:
        return fail(board, "`status` gave no board line")
    print("status: " + m.group(0).decode())
    return 0


def check_board(board):
    """Every driver reports its state: QEMU has no bxCAN, so CAN must say why it is down."""
    if not boot(board):
        return fail(board, "CLI did not start")
    if not board.command("board", r"params flash: [^\r\n]*\r?\n"):
        return fail(board, "`board` gave no driver report")
    text = board.text()
    for want in ("HSI, fallback: HSE did not start", "motors: DShot600 on TIM8",
                 "can: bxCAN did not acknowledge init mode", "imu: no IMU answered"):
        if want not in text:
            return fail(board, "`board` report lacks: " + want)
    print("board report complete")
    return 0


def check_network(board):
    """The embedded model passes the boot check and `board` reports the prepared engine."""
    m = board.read_until(r"network: ([^\r\n]*)\r?\n", BOOT_TIMEOUT_S)
    if not m:
        return fail(board, "no network line at boot")
    if not m.group(1).startswith(b"f405 int8 model ok"):
        return fail(board, "the embedded model was not accepted: " + m.group(1).decode())
    if not boot(board):
        return fail(board, "CLI did not start")
    r = board.command("board", r"network: ([^\r\n]*)\r?\n")
    if not r or b"kernels cortex-m4" not in r.group(1):
        return fail(board, "`board` does not report the prepared engine with the Cortex-M4 kernels")
    print("boot: " + m.group(1).decode() + "; board: " + r.group(1).decode())
    return 0


def elf_file_offset(elf, address):
    """File offset of a virtual address in an ELF32 little-endian image (its PT_LOAD segment)."""
    with open(elf, "rb") as f:
        data = f.read()
    phoff, = struct.unpack_from("<I", data, 28)
    phentsize, phnum = struct.unpack_from("<HH", data, 42)
    for i in range(phnum):
        p_type, p_offset, p_vaddr, _, p_filesz = struct.unpack_from("<5I", data, phoff + i * phentsize)
        if p_type == 1 and p_vaddr <= address < p_vaddr + p_filesz:
            return p_offset + address - p_vaddr
    return None


def boot_patched_model(board, patch, want):
    """Boots a copy of the image whose embedded model `patch(bytearray)` changed; the boot line
    must start with `want` and the CLI must still start."""
    board.close()
    qemu, elf = board.qemu, board.elf
    nm = shutil.which("arm-none-eabi-nm")
    if nm is None:
        print("SKIP: arm-none-eabi-nm not found (Debian package binutils-arm-none-eabi)")
        return SKIP
    syms = subprocess.run([nm, elf], capture_output=True, text=True).stdout
    m = re.search(r"^([0-9a-f]+) \S canopy_f405_model_begin$", syms, re.M)
    if not m:
        print("FAIL: no canopy_f405_model_begin symbol in " + elf)
        return 1
    begin = elf_file_offset(elf, int(m.group(1), 16))
    if begin is None:
        print("FAIL: the model's address is in no loadable segment")
        return 1
    data = bytearray(open(elf, "rb").read())
    size, = struct.unpack_from("<I", data, begin + 12)  # header: file_bytes
    model = bytearray(data[begin:begin + size])
    patch(model)
    data[begin:begin + size] = model
    with tempfile.TemporaryDirectory() as tmp:
        bad = os.path.join(tmp, "patched.elf")
        open(bad, "wb").write(bytes(data))
        patched = Board(qemu, bad)
        try:
            r = patched.read_until(r"network: ([^\r\n]*)\r?\n", BOOT_TIMEOUT_S)
            if not r or not r.group(1).startswith(want.encode()):
                return fail(patched, "the patched model was not refused with '%s'" % want)
            if not boot(patched):
                return fail(patched, "CLI did not start after the refusal")
            print("refused: " + r.group(1).decode())
            return 0
        finally:
            patched.close()


def with_crc(model):
    """Stores the CRC-32 of bytes [0, size - 4) in the last 4 (docs/nn-format.md)."""
    struct.pack_into("<I", model, len(model) - 4, zlib.crc32(bytes(model[:-4])))


def check_network_corrupt(board):
    """One flipped byte in the embedded model's tensor data: refused by its CRC."""
    def flip(model):
        model[4096] ^= 0x5A
    return boot_patched_model(board, flip, "model refused (crc_mismatch)")


def check_network_wrong_preset(board):
    """A valid file of another preset (name and id of `paper`, CRC redone): refused by name."""
    def paper(model):
        model[16:32] = b"paper".ljust(16, b"\0")
        model[32] = 1
        with_crc(model)
    return boot_patched_model(board, paper, "model refused (wrong_preset)")


def task_runs(text):
    """{task: runs} from the `tasks` table (rows: name then numbers)."""
    rows = {}
    for line in text.splitlines():
        parts = line.split()
        # "00 imu  1000  952  887  7  0.7  2868  15  3221": id, name, figures; runs is last.
        if len(parts) >= 4 and parts[0].isdigit() and re.fullmatch(r"[a-z_]+", parts[1]):
            rows[parts[1]] = int(parts[-1]) if parts[-1].isdigit() else -1
    return rows


def check_tasks(board):
    """The scheduler runs: the real-time chain's run count grows between two `tasks`."""
    if not boot(board):
        return fail(board, "CLI did not start")
    if not board.command("tasks", r"(?i)total[^\r\n]*\r?\n"):
        return fail(board, "`tasks` printed no table")
    first = task_runs(board.text())
    time.sleep(1.0)
    if not board.command("tasks", r"(?i)total[^\r\n]*\r?\n"):
        return fail(board, "second `tasks` printed no table")
    second = task_runs(board.text())
    if "imu" not in first or "imu" not in second:
        return fail(board, "no imu task row in the table")
    grew = [t for t in second if t in first and second[t] > first[t] >= 0]
    if "imu" not in grew:
        return fail(board, "the imu task's run count did not grow in 1 s: the scheduler is not running")
    print("tasks running: " + ", ".join(sorted(grew)))
    return 0


def task_row(text, name):
    """The figures of one `tasks` row: rate, real, max, avg, load, late, overrun, runs."""
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 10 and parts[0].isdigit() and parts[1] == name:
            return dict(zip(("rate", "real", "max", "avg", "load", "late", "overrun", "runs"),
                            (float(p) for p in parts[2:])))
    return None


def check_camera_frames(board):
    """Camera frames on USART3 reach the board's link: a corrupt frame is refused, the next good
    one accepted, and the network
    slot has its camera and model (`network` no longer says absent). QEMU's own clock: under
    -icount the USART model moves about one byte per millisecond of virtual time (one per
    SysTick exit of the vCPU), so a frame would outlast the 5 ms inter-byte gap
    (docs/boards.md)."""
    board.close()
    cam = Board(board.qemu, board.elf, camera=True)
    try:
        if cam.camera is None:
            return fail(cam, "QEMU did not open the USART3 socket")
        if not cam.read_until(r"camera link: USART3 RX at 2000000 baud", BOOT_TIMEOUT_S):
            return fail(cam, "the camera link did not start")
        if not boot(cam):
            return fail(cam, "CLI did not start")
        def link_counts():
            m = cam.command("board", r"camera link: [^\r\n]*accepted (\d+) missed \d+ dropped ([^\r\n]*) hw_")
            if not m:
                return None, {}
            return int(m.group(1)), {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", m.group(2).decode())}

        def wait_accounted(total, deadline):
            while time.monotonic() < deadline:
                accepted, drops = link_counts()
                if accepted is not None and accepted + sum(drops.values()) >= total:
                    return accepted, drops
                time.sleep(0.3)
            return link_counts()

        # QEMU's serial backend can stall on a loaded host (the image allows 250 ms of silence
        # inside a frame in the emulator, board time runs with the wall clock here); should a
        # good frame still end as `truncated`, the next one is sent, up to 7.
        t0 = time.monotonic()
        deadline = t0 + 60.0
        bad = bytearray(camera_frame(1, 100000))
        bad[5000] ^= 0x10   # one flipped payload bit
        cam.camera.sendall(bytes(bad))
        accepted, drops = wait_accounted(1, deadline)
        if accepted != 0 or drops.get("bad_crc", 0) != 1:
            return fail(cam, "a corrupt frame: accepted %s, dropped %s" % (accepted, drops))
        sent = 1
        while accepted == 0 and sent < 8 and time.monotonic() < deadline:
            sent += 1
            cam.camera.sendall(camera_frame(sent, sent * 100000))
            accepted, drops = wait_accounted(sent, deadline)
        if accepted != 1 or accepted + sum(drops.values()) != sent:
            return fail(cam, "%d frames sent (the first corrupt): accepted %s, dropped %s"
                        % (sent, accepted, drops))
        m = cam.command("network", r"network (absent|frames)")
        if not m or m.group(1) != b"frames":
            return fail(cam, "the network slot has no camera and model")
        print("camera link: %d frames sent, accepted %d, dropped %s (%.1f s); network slot has "
              "camera and model" % (sent, accepted, {k: v for k, v in drops.items() if v},
                                    time.monotonic() - t0))
        return 0
    finally:
        cam.close()


ICOUNT_SETTLE_S = 7.0   # wall seconds before the listing: >= 5000 rate-loop runs at QEMU's pace here
TASKS_AGAIN_S = 1.0     # between the listings after it


def check_tasks_icount(board):
    """Under the instruction-counted clock (ICOUNT) the 1 kHz chain never starts late (more than
    10 % of its period) in 5 s of board time, nor while `tasks` is listed three times, and the
    network slot is in the table."""
    board.close()
    ic = Board(board.qemu, board.elf, icount=True)
    try:
        if not boot(ic):
            return fail(ic, "CLI did not start")
        # A `tasks` listing once the board has run 5000 rate-loop starts (each retry waits for
        # a fresh 5000), then two more: the console writes the table a row per CLI job (~85 us
        # at shift=3, docs/boards.md), so listing it costs the rate loop no start.
        rate = net = None
        deadline = time.monotonic() + 60.0
        earlier = 0
        while time.monotonic() < deadline:
            time.sleep(ICOUNT_SETTLE_S)
            if ic.command("tasks", r"(?i)total[^\r\n]*\r?\n"):
                rate, net = task_row(ic.text(), "rate"), task_row(ic.text(), "network")
                if rate is not None and rate["runs"] - earlier >= 5000:
                    break
                if rate is not None:
                    earlier = rate["runs"]
        for _ in range(2 if rate is not None else 0):
            time.sleep(TASKS_AGAIN_S)
            if not ic.command("tasks", r"(?i)total[^\r\n]*\r?\n"):
                return fail(ic, "no answer to a second `tasks`")
            last = ic.text()[ic.text().rfind("id task"):]
            rate, net = task_row(last, "rate"), task_row(last, "network")
        if rate is None or net is None:
            return fail(ic, "no rate or network row in `tasks`")
        if rate["runs"] < 5000 or rate["late"] != 0:
            return fail(ic, "rate loop: %d runs, %d late starts" % (rate["runs"], rate["late"]))
        print("-icount %s: rate loop %d runs, 0 late, max %d us; network slot %d runs"
              % (ICOUNT, rate["runs"], rate["max"], net["runs"]))
        return 0
    finally:
        ic.close()


def transcript(board):
    ok = boot(board)
    print(board.text())
    if not ok:
        return 1
    for cmd in ("version", "status", "tasks", "board"):
        board.command(cmd, r"(?i)(total|params flash|board MatekF405|# Canopy)[^\r\n]*\r?\n")
        time.sleep(0.3)
        board.read_until(r"\Z\A", 0.3)   # collect whatever else arrived
        print(board.text())
    return 0


CHECKS = {
    "banner": check_banner,
    "clock_fallback": check_clock_fallback,
    "imu_absent": check_imu_absent,
    "version": check_version,
    "status": check_status,
    "tasks": check_tasks,
    "board": check_board,
    "network": check_network,
    "network_corrupt": check_network_corrupt,
    "network_wrong_preset": check_network_wrong_preset,
    "camera_frames": check_camera_frames,
    "tasks_icount": check_tasks_icount,
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--qemu", default="qemu-system-arm")
    ap.add_argument("--elf", required=True)
    ap.add_argument("--transcript", action="store_true")
    ap.add_argument("check", nargs="?", choices=sorted(CHECKS))
    a = ap.parse_args()
    if not os.path.exists(a.elf):
        print("SKIP: %s not built (cmake --preset matekf405 && cmake --build --preset matekf405)" % a.elf)
        return SKIP
    if shutil.which(a.qemu) is None:
        print("SKIP: %s not found (Debian package qemu-system-arm)" % a.qemu)
        return SKIP
    board = Board(a.qemu, a.elf)
    try:
        if a.transcript:
            return transcript(board)
        if not a.check:
            ap.error("name a check or --transcript")
        return CHECKS[a.check](board)
    finally:
        board.close()


if __name__ == "__main__":
    sys.exit(main())
