"""What qemu_link_rate.py and qemu_semihost_rate.py share: this side's own frame encoder (zlib's
CRC-32, not the firmware's code), the tools they need, and the cross-compile of an M4 bench
program with the frame_link receiver for QEMU netduinoplus2."""
import binascii
import os
import shutil
import struct
import subprocess
import sys
import time

W, H = 64, 64
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
POLL_S = 0.005   # between looks at the board's UART file
TOOLS = (("arm-none-eabi-g++", "gcc-arm-none-eabi"), ("qemu-system-arm", "qemu-system-arm"))


def frame(seq, capture_us):
    """One encoded W x H BGR frame, its pixels a pattern of seq."""
    px = bytes((i * 31 + seq * 7) & 0xFF for i in range(W * H * 3))
    head = b"CFRM" + struct.pack("<BBHHHIQI", 1, 1, W, H, 0, seq, capture_us, len(px))
    return head + struct.pack("<I", binascii.crc32(head + px)) + px


def missing_tool():
    """'SKIP: ...' naming the first missing tool and its Debian package, or None."""
    for tool, pkg in TOOLS:
        if shutil.which(tool) is None:
            return "SKIP: %s not found (Debian package %s)" % (tool, pkg)
    return None


def build(elf, main_cpp, sources, defines):
    """Cross-compiles bench/frame_link/MAIN_CPP with the board's startup, frame_link and SOURCES
    (paths below the repository root) into ELF; DEFINES: -D options."""
    subprocess.run(["arm-none-eabi-g++", "-std=c++20", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard",
                    "-mfpu=fpv4-sp-d16", "-Os", "-fno-exceptions", "-fno-rtti", "-fno-threadsafe-statics",
                    "-fno-use-cxa-atexit", "-DCANOPY_BOARD_PROVIDES_ASSERT"] + list(defines) +
                   ["-imacros", ROOT + "/toolchains/arm-none-eabi-stdint.h", "-I" + ROOT,
                    "-T" + ROOT + "/boards/matekf405/stm32f405.ld", "-nostartfiles", "--specs=nano.specs",
                    ROOT + "/boards/matekf405/startup.cpp", ROOT + "/bench/frame_link/" + main_cpp,
                    ROOT + "/drivers/frame_link/frame_link.cpp"] + [ROOT + "/" + s for s in sources] + ["-o", elf],
                   check=True, stderr=subprocess.DEVNULL)


def wait_line(path, marker, timeout_s, what, proc=None):
    """The line of PATH (the board's UART1 file) that starts at MARKER, once it is whole; exits
    saying WHAT did not come when TIMEOUT_S pass first or PROC (QEMU) ends."""
    deadline = time.time() + timeout_s
    while True:
        text = open(path, "rb").read().decode(errors="replace") if os.path.exists(path) else ""
        at = text.find(marker)
        if at >= 0 and "\n" in text[at:]:
            return text[at:].split("\n")[0]
        if time.time() > deadline or (proc is not None and proc.poll() is not None):
            sys.exit("%s within %d s: %s" % (what, timeout_s, text))
        time.sleep(POLL_S)
