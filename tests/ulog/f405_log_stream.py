#!/usr/bin/python3
"""The MatekF405 image's own flight log, streamed over its console in QEMU and read by a reader
no one here wrote (npm @foxglove/ulog). Boots the image (tests/board/qemu_f405.py's Board),
lets it log, sends `log list` (which must name the RAM backend: QEMU models no flash chip) and `log stream`, rebuilds the .ulg from the ULOGHEX lines and
checks the frame (size, CRC-32), then foxglove_check.cjs against: the topics and fields the
SITL build of the same core logs (canopy-fw --summary, `ulog.topics`: same profile, same Hub),
each at most at its rate (QEMU has no IMU, so most topics never publish), and the parameters
equal to the image's own CLI `get`. Exit 0 pass, 1 fail, 77 skip (what is missing is named).

  f405_log_stream.py --qemu QEMU --elf IMAGE --fw CANOPY_FW --npm NPM_DIR --work DIR
"""
import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "board"))
import qemu_f405  # noqa: E402  (the board harness: Board, boot)

SKIP = 77
LOG_SECONDS = 1.0          # of QEMU time to log before streaming
STREAM_TIMEOUT_S = 60.0    # 8 KiB as hex lines at QEMU's USART speed


def fail(board, why):
    print("FAIL: " + why)
    if board is not None:
        print("---- serial output (tail) ----")
        print(board.text()[-1500:])
    return 1


def sitl_topics(fw, work):
    """What canopy-fw logs: its --summary's ulog.topics (the same profile and Hub as the image)."""
    bus = "f405log%d" % os.getpid()
    summary, log = os.path.join(work, "sitl.json"), os.path.join(work, "sitl.ulg")
    p = subprocess.Popen([fw, "--bus", "local:" + bus, "--console", "none", "--summary", summary, "--ulog", log],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(0.5)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=10)
    try:
        os.unlink("/dev/shm/canopy-bus-" + bus)
    except FileNotFoundError:
        pass
    with open(summary) as f:
        return json.load(f)["ulog"]["topics"]


def parameters(board):
    """The image's `get` listing as numbers (ON/OFF as 1/0, an enum as its allowed index: `get
    NAME` says which integers are enum names)."""
    if not board.command("get", r"auto_fence = \S+\r\n"):
        return None
    values = dict(re.findall(r"^(?:# )?([a-z0-9_]+) = (\S+)\r$", board.text(), re.M))
    out = {}
    for name, v in values.items():
        if v in ("ON", "OFF"):
            out[name] = 1 if v == "ON" else 0
            continue
        try:   # a fraction is a float parameter; an integer may also be an enum's name (ser_baud)
            out[name] = float(v)
            if not re.fullmatch(r"-?[0-9]+", v):
                continue
        except ValueError:
            pass
        if not board.command("get " + name, r"allowed ([^\r]*)\r\n"):
            return None
        detail = board.text()
        if not re.search(r"^  enum,", detail, re.M):
            continue
        allowed = [a.strip() for a in re.search(r"allowed ([^\r]*)\r\n", detail).group(1).split(",")]
        out[name] = allowed.index(v)
    return out


def main():
    ap = argparse.ArgumentParser()
    for flag in ("--qemu", "--elf", "--fw", "--npm", "--work"):
        ap.add_argument(flag, required=True)
    a = ap.parse_args()
    if not os.path.isfile(a.elf):
        print("SKIP: no MatekF405 image at %s (cmake --build --preset matekf405)" % a.elf)
        return SKIP
    for tool in (a.qemu, "node"):
        if shutil.which(tool) is None:
            print("SKIP: %s is not installed" % tool)
            return SKIP
    if not os.path.isfile(os.path.join(a.npm, "node_modules/@foxglove/ulog/package.json")):
        print("SKIP: npm package @foxglove/ulog is not installed in %s" % a.npm)
        return SKIP
    os.makedirs(a.work, exist_ok=True)
    topics = sitl_topics(a.fw, a.work)

    board = qemu_f405.Board(a.qemu, a.elf)
    try:
        if not qemu_f405.boot(board):
            return fail(board, "the image did not boot to its CLI")
        if not board.read_until(r"log: ULog in the emulator.s RAM", qemu_f405.BOOT_TIMEOUT_S):
            return fail(board, "the image did not start its flight log")
        time.sleep(LOG_SECONDS)
        if not board.command("log list", r"log 0: [^\r]*\r\n"):
            return fail(board, "no answer to `log list`")
        print(re.search(r"log 0: [^\r]*", board.text()).group(0))
        # QEMU models no flash chip on SPI3: the list names the RAM backend and why.
        if not re.search(r"log backend: RAM, one log until the next boot \(no flash chip on SPI3: ", board.text()):
            return fail(board, "`log list` does not name the RAM backend and the missing flash chip")
        params = parameters(board)
        if params is None:
            return fail(board, "no parameter listing from `get`")
        if not board.command("log stream", r"ULOGEND\r\n", STREAM_TIMEOUT_S):
            return fail(board, "`log stream` did not end with ULOGEND")
        text = board.text()
        head = re.search(r"ULOGSTREAM ([0-9a-f]+) ([0-9a-f]{8})\r\n", text)
        if not head:
            return fail(board, "no ULOGSTREAM frame header")
        size, crc = int(head.group(1), 16), int(head.group(2), 16)
        data = bytes.fromhex("".join(re.findall(r"^ULOGHEX ([0-9a-f]+)\r$", text, re.M)))
        if len(data) != size or zlib.crc32(data) != crc:
            return fail(board, "stream: %d bytes, CRC %08x; frame says %d bytes, CRC %08x"
                        % (len(data), zlib.crc32(data), size, crc))
        # The log is checked for what it says it holds: a store that filled up stopped logging.
        if not board.command("log erase", r"log erased, a new log started\r\n"):
            return fail(board, "`log erase` did not start a new log")
        if not board.command("log list", r"log 0: \d+ of"):
            return fail(board, "no `log list` after erase")
    finally:
        board.close()
    ulg = os.path.join(a.work, "f405.ulg")
    with open(ulg, "wb") as f:
        f.write(data)
    print("f405 log: %d bytes, CRC-32 %08x ok" % (size, crc))
    expect = {"seconds": 600, "params": params,
              "topics": {n: {"rate_hz": t["rate_hz"] or 1000, "fields": t["fields"], "count": "at_most"}
                         for n, t in topics.items()}}
    with open(os.path.join(a.work, "f405.json"), "w") as f:
        json.dump(expect, f)
    r = subprocess.run(["node", os.path.join(HERE, "foxglove_check.cjs"), a.npm, ulg,
                        os.path.join(a.work, "f405.json")])
    if r.returncode != 0:
        print("FAIL: @foxglove/ulog disagrees with the image's log")
        return 1
    print("PASS: f405_log_stream")
    return 0


if __name__ == "__main__":
    sys.exit(main())
