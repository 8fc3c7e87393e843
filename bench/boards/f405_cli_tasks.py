#!/usr/bin/python3
"""What the board's CLI costs its rate loop: boots the MatekF405 image in QEMU under
-icount shift=3,sleep=off (board time stands for the M4's), lets the scheduler run, then types
`tasks reset` and `tasks` N times (SETTLE_S of wall time between), and prints from the last
listing the `cli` job's longest run and the rate loop's late starts since the reset.

  f405_cli_tasks.py ELF [--polls N] [--qemu qemu-system-arm]

One line out: `ELF: N x tasks: cli job max M us, rate loop late L of R runs`."""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "board"))
import qemu_f405  # noqa: E402  (the QEMU harness: Board, boot, task_row)

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("elf")
ap.add_argument("--polls", type=int, default=5)
ap.add_argument("--qemu", default="qemu-system-arm")
a = ap.parse_args()
SETTLE_S = 2.0
board = qemu_f405.Board(a.qemu, a.elf, icount=True)
try:
    if not qemu_f405.boot(board):
        sys.exit("the image's CLI did not start")
    time.sleep(qemu_f405.ICOUNT_SETTLE_S)
    board.command("tasks reset", r"reset[^\r\n]*\r?\n")
    for _ in range(a.polls):
        time.sleep(SETTLE_S)
        if not board.command("tasks", r"(?i)total[^\r\n]*\r?\n"):
            sys.exit("no answer to tasks")
    last = board.text()[board.text().rfind("id task"):]   # the last listing
    rate, cli = qemu_f405.task_row(last, "rate"), qemu_f405.task_row(last, "cli")
    print("%s: %d x tasks: cli job max %d us, rate loop late %d of %d runs"
          % (os.path.basename(a.elf), a.polls, cli["max"], rate["late"], rate["runs"]))
finally:
    board.close()
