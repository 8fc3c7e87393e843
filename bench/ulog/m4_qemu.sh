#!/usr/bin/env bash
# Logger cost per 1 kHz tick on a Cortex-M4 (QEMU netduinoplus2 = STM32F405): instructions for
# 1000 synthetic-flight steps with Logger::tick + drain, minus the same steps alone (QEMU
# -icount shift=0, SysTick calibrated in the same run). Needs arm-none-eabi-g++ and
# qemu-system-arm (bench/m4/qemu_run.sh builds and boots it).   bench/ulog/m4_qemu.sh WORK_DIR
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$1"
work=$(cd "$1" && pwd)
line=$("$root/bench/m4/qemu_run.sh" "$work" ulog_m4 ULOGM4 -- -O2 -I"$root" \
  "$root/bench/ulog/m4_qemu_main.cpp" "$root/firmware/ulog/ulog.cpp" "$root/firmware/params/params.cpp")
read -r _ _ cal _ step _ steplog _ dropped _ bytes <<< "$line"
/usr/bin/python3 - "$cal" "$step" "$steplog" "$dropped" "$bytes" <<'PY'
import sys
cal, step, steplog, dropped, nbytes = (int(v, 16) for v in sys.argv[1:])
per_insn = cal / 4.0e6
s, l = step / per_insn / 1000, steplog / per_insn / 1000
print("cortex-m4 per 1 kHz tick: step %.0f instructions, step+log %.0f, logger %.0f instructions "
      "(%d bytes logged in 1 s, %d dropped)" % (s, l, l - s, nbytes, dropped))
PY
