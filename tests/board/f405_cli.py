#!/usr/bin/python3
"""The MatekF405 image's own CLI during a HIL flight: `canopy run --board matekf405` flies the
short F405 hover with the board's CLI on a Unix socket (--fw-arg --console unix:PATH, as
`canopy fly --board matekf405` wires its pane), two float parameters set before lockstep
(`--set`, the path that once hard-faulted the image), and, mid-flight, these lines typed into
the socket:

  stack            the board's deepest stack fits the linker's reserve (a scan of ~0.6 ms:
                   sent before `tasks reset`, which starts the statistics afresh)
  board            the board's report, a row per CLI job (its camera-link counters included)
  tasks            the board's scheduler table comes back: the rate loop's row with its late
                   count, the network slot, the total line; since the reset no CLI job took
                   more than MAX_CLI_JOB_US of board time (listings are written a row per job)
  get auto_fence   the float set before lockstep stuck (37.5), likewise rate_roll_p

Also checked: the mission is flown, canopy-hil counted the lines it forwarded, and first a run
whose `--set` the board refuses (out of range) stops before lockstep naming it. Exit 0 pass,
1 fail, 77 skip naming what is missing (qemu-system-arm, the image)."""
import argparse
import json
import os
import re
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time

RUN_TIMEOUT_S = 280
CONNECT_TIMEOUT_S = 60
SEND_AFTER_S = 4.0          # wall time after the board's CLI answers its hello: airborne by then
ANSWER_TIMEOUT_S = 120
# A CLI job's longest run on the board's clock (-icount shift=3): one `tasks` row is ~85 us
# (docs/boards.md); the whole table in one job was ~950 us.
MAX_CLI_JOB_US = 150
LINES = ["stack", "tasks reset", "board", "tasks", "get auto_fence", "get rate_roll_p"]

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--canopy", required=True)
ap.add_argument("--image", required=True)
ap.add_argument("--mission", required=True)
a = ap.parse_args()


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


if shutil.which("qemu-system-arm") is None:
    print("SKIP: qemu-system-arm not found (Debian package qemu-system-arm)")
    sys.exit(77)
if not os.path.isfile(a.image):
    print("SKIP: %s not built (cmake --preset matekf405 && cmake --build --preset matekf405 "
          "--target canopy_matekf405)" % a.image)
    sys.exit(77)

with tempfile.TemporaryDirectory() as tmp:
    bad = subprocess.run([a.canopy, "run", "--board", "matekf405", "--script", a.mission, "--json",
                          os.path.join(tmp, "bad.json"), "--mavlink", "off", "--quiet",
                          "--fw-arg", "--set", "--fw-arg", "rate_roll_p=9"],
                         env=dict(os.environ, CANOPY_F405_IMAGE=a.image), capture_output=True, text=True,
                         timeout=RUN_TIMEOUT_S)
    if bad.returncode == 0 or "refused by the board" not in bad.stderr or "out of range" not in bad.stderr:
        fail("a --set out of range was not refused by name (exit %d): %s" % (bad.returncode, bad.stderr[-1000:]))
    sock_path = os.path.join(tmp, "cli.sock")
    out = os.path.join(tmp, "run.json")
    cmd = [a.canopy, "run", "--board", "matekf405", "--script", a.mission, "--json", out,
           "--mavlink", "off", "--quiet", "--fw-arg", "--console", "--fw-arg", "unix:" + sock_path,
           "--fw-arg", "--set", "--fw-arg", "auto_fence=37.5",
           "--fw-arg", "--set", "--fw-arg", "rate_roll_p=0.125"]
    run = subprocess.Popen(cmd, env=dict(os.environ, CANOPY_F405_IMAGE=a.image),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cli = None
    end = time.monotonic() + CONNECT_TIMEOUT_S
    while cli is None and time.monotonic() < end and run.poll() is None:
        try:
            cli = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            cli.connect(sock_path)
        except OSError:
            cli = None
            time.sleep(0.2)
    if cli is None:
        run.kill()
        fail("no CLI socket from canopy-hil within %d s: %s" % (CONNECT_TIMEOUT_S, run.communicate()[1][-2000:]))
    text = b""

    def read_until(pattern, timeout_s):
        global text
        end = time.monotonic() + timeout_s
        while not re.search(pattern, text) and time.monotonic() < end:
            r, _, _ = select.select([cli], [], [], 0.2)
            if r:
                chunk = cli.recv(4096)
                if not chunk:
                    break
                text += chunk
        return re.search(pattern, text)

    if not read_until(rb"type help", 10):
        fail("no hello on the CLI socket: %r" % text)
    time.sleep(SEND_AFTER_S)
    cli.sendall(("\r\n".join(LINES) + "\r\n").encode())
    got = read_until(rb"rate_roll_p = [^\r]*\r\n(.*\r\n){2}", ANSWER_TIMEOUT_S)
    cli.close()
    stdout, stderr = run.communicate(timeout=RUN_TIMEOUT_S)
    answer = text.decode(errors="replace")
    print(answer[-3000:])
    if not got:
        fail("the board did not answer all of %s: %r" % (LINES, answer[-2000:]))
    if run.returncode != 0:
        fail("canopy run --board matekf405 exited %d: %s" % (run.returncode, stderr[-2000:]))
    j = json.load(open(out))
    if not (j["ok"] and j["mission"]["ok"] and j["final_on_ground"]):
        fail("the hover was not flown")
    if not re.search(r"stack: \d+ B deepest since reset, \d+ B reserved", answer):
        fail("the stack command's line is missing")
    if not re.search(r"camera link: USART3 RX [^\r\n]*accepted \d+ [^\r\n]* line_errors \d+", answer):
        fail("the board command's camera-link row is missing or cut")
    # Each answer follows the prompt ("# ") on its line: the CLI does not echo line-mode input.
    rate = re.search(r"^\d\d rate +\d+ +\d+ +\d+ +\d+ +[\d.]+ +(\d+) +\d+ +(\d+)", answer, re.M)
    network = re.search(r"^\d\d network +10 ", answer, re.M)
    if not (re.search(r"^(# )?id task +rate/hz", answer, re.M) and rate and network
            and re.search(r"^Total CPU load", answer, re.M)):
        fail("the tasks table lacks its header, the rate row (late count), the network row or the total")
    if int(rate.group(2)) <= 0:
        fail("the rate loop's row shows no runs: %s" % rate.group(0))
    if not re.search(r"^(# )?auto_fence = 37\.5\r?$", answer, re.M):
        fail("get auto_fence does not return the float set before lockstep (37.5)")
    if not re.search(r"^(# )?rate_roll_p = 0\.125\r?$", answer, re.M):
        fail("get rate_roll_p does not return the float set before lockstep (0.125)")
    fw = json.load(open(out + ".fw.json"))
    stack = fw.get("stack", {})
    if not stack or stack["used_bytes"] > stack["reserved_bytes"]:
        fail("the board's stack (%s) is missing or deeper than the linker's reserve" % stack)
    if fw["hil"]["cli_lines"] != len(LINES):
        fail("canopy-hil forwarded %s CLI lines, sent %d" % (fw["hil"]["cli_lines"], len(LINES)))
    cli_job = fw["tasks"]["cli"]
    print("rate loop late %s in %s runs (tasks row mid-flight); cli job max %d us; stack %d of %d B"
          % (rate.group(1), rate.group(2), cli_job["max_us"], stack["used_bytes"], stack["reserved_bytes"]))
    if cli_job["max_us"] > MAX_CLI_JOB_US:
        fail("a CLI job took %d us of board time (limit %d)" % (cli_job["max_us"], MAX_CLI_JOB_US))
    sys.exit(0)
