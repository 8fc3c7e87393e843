#!/usr/bin/env bash
# Logger cost per 1 kHz tick on a Cortex-M4 (QEMU netduinoplus2 = STM32F405): instructions for
# 1000 synthetic-flight steps with Logger::tick + drain, minus the same steps alone (QEMU
# -icount shift=0, SysTick calibrated in the same run). Needs arm-none-eabi-g++ and
# qemu-system-arm.   bench/ulog/m4_qemu.sh WORK_DIR
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$1"
work=$(cd "$1" && pwd)
arm-none-eabi-g++ -std=c++20 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -O2 \
  -fno-exceptions -fno-rtti -fno-threadsafe-statics -fno-use-cxa-atexit -DCANOPY_BOARD_PROVIDES_ASSERT \
  -imacros "$root/toolchains/arm-none-eabi-stdint.h" -I"$root" \
  -T"$root/boards/matekf405/stm32f405.ld" -nostartfiles --specs=nano.specs \
  "$root/boards/matekf405/startup.cpp" "$root/bench/ulog/m4_qemu_main.cpp" \
  "$root/firmware/ulog/ulog.cpp" "$root/firmware/params/params.cpp" \
  -o "$work/ulog_m4.elf" 2> >(grep -v 'is not implemented and will always fail' >&2)
arm-none-eabi-size "$work/ulog_m4.elf"
timeout 120 qemu-system-arm -M netduinoplus2 -nographic -monitor none -icount shift=0 \
  -kernel "$work/ulog_m4.elf" > "$work/qemu.txt" 2>&1 &
qpid=$!
for _ in $(seq 1 120); do grep -q 'ULOGM4' "$work/qemu.txt" && break; sleep 1; done
kill "$qpid" 2>/dev/null || true
line=$(grep -a 'ULOGM4' "$work/qemu.txt") || { echo "no result from QEMU:"; cat "$work/qemu.txt"; exit 1; }
read -r _ _ cal _ step _ steplog _ dropped _ bytes <<< "$line"
/usr/bin/python3 - "$cal" "$step" "$steplog" "$dropped" "$bytes" <<'PY'
import sys
cal, step, steplog, dropped, nbytes = (int(v, 16) for v in sys.argv[1:])
per_insn = cal / 4.0e6
s, l = step / per_insn / 1000, steplog / per_insn / 1000
print("cortex-m4 per 1 kHz tick: step %.0f instructions, step+log %.0f, logger %.0f instructions "
      "(%d bytes logged in 1 s, %d dropped)" % (s, l, l - s, nbytes, dropped))
PY
