#!/usr/bin/env bash
# Camera link cost on a Cortex-M4 (QEMU netduinoplus2 = STM32F405): instructions per 64x64
# frame for frame_link::Receiver::feed (64-byte chunks) and for stm32::FrameUart (one byte per
# interrupt + poll every 1 ms), QEMU -icount shift=0 with SysTick calibrated in the same run.
# Needs arm-none-eabi-g++ and qemu-system-arm (bench/m4/qemu_run.sh builds and boots it).
#   bench/frame_link/m4_qemu.sh WORK_DIR
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$1"
work=$(cd "$1" && pwd)
line=$("$root/bench/m4/qemu_run.sh" "$work" frame_link_m4 FRAMEM4 -- -Os -I"$root" \
  "$root/bench/frame_link/m4_qemu_main.cpp" "$root/drivers/frame_link/frame_link.cpp" \
  "$root/drivers/stm32_frame_uart/stm32_frame_uart.cpp")
read -r _ _ cal _ feed _ isr _ poll _ acc _ uacc <<< "$line"
/usr/bin/python3 - "$cal" "$feed" "$isr" "$poll" "$acc" "$uacc" <<'PY'
import sys
cal, feed, isr, poll, acc, uacc = (int(v, 16) for v in sys.argv[1:])
frames, frame_bytes, hz, mhz = 8, 12320, 10, 168
if acc != frames or uacc != frames:
    sys.exit("frames accepted: receiver %d, uart %d of %d" % (acc, uacc, frames))
per_insn = cal / 4.0e6
f, i, p = (v / per_insn / frames for v in (feed, isr, poll))
print("cortex-m4 per 64x64 frame (%d bytes), instructions: Receiver::feed %.0f (%.1f per byte); "
      "FrameUart on_irq %.0f (%.1f per byte) + poll %.0f (%.1f per byte); link total at %d Hz: %.2f %% "
      "of %d MHz at one instruction per cycle" % (frame_bytes, f, f / frame_bytes, i, i / frame_bytes,
                                                  p, p / frame_bytes, hz, 100.0 * (i + p) * hz / (mhz * 1e6), mhz))
PY
