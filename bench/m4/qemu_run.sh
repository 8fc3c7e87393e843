#!/usr/bin/env bash
# The Cortex-M4 benches' runner: builds one bare-metal program for QEMU netduinoplus2
# (= STM32F405: the F405 image's CPU flags, boards/matekf405's startup and linker script, newlib
# nano), boots it under `-icount shift=0` (one instruction per virtual ns, so SysTick ticks
# count instructions once calibrated) and prints the first output line that contains TAG.
# The caller gives the optimisation level, include paths and sources (and libraries); this
# tree is searched after them (-idirafter) for what startup.cpp includes that an older tree lacks:
#   bench/m4/qemu_run.sh WORK_DIR NAME TAG -- G++ARGS...
# writes WORK_DIR/NAME.elf and WORK_DIR/NAME.qemu.txt; exit 1 when QEMU prints no TAG line
# within 120 s (the output is shown). Needs arm-none-eabi-g++ and qemu-system-arm.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
usage="usage: bench/m4/qemu_run.sh WORK_DIR NAME TAG -- G++ARGS..."
[[ $# -ge 4 && $4 == "--" ]] || { echo "$usage" >&2; exit 2; }
work=$1 name=$2 tag=$3
shift 4
for tool in arm-none-eabi-g++ qemu-system-arm; do
  command -v "$tool" > /dev/null || { echo "qemu_run.sh: $tool not found" >&2; exit 2; }
done
mkdir -p "$work"
elf=$work/$name.elf out=$work/$name.qemu.txt
arm-none-eabi-g++ -std=c++20 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 \
  -fno-exceptions -fno-rtti -fno-threadsafe-statics -fno-use-cxa-atexit -DCANOPY_BOARD_PROVIDES_ASSERT \
  -imacros "$root/toolchains/arm-none-eabi-stdint.h" \
  -T"$root/boards/matekf405/stm32f405.ld" -nostartfiles --specs=nano.specs \
  "$root/boards/matekf405/startup.cpp" "$@" -idirafter "$root" \
  -o "$elf" 2> >(grep -v 'is not implemented and will always fail' >&2)
arm-none-eabi-size "$elf" >&2
timeout 120 qemu-system-arm -M netduinoplus2 -nographic -monitor none -icount shift=0 \
  -kernel "$elf" > "$out" 2>&1 &
qpid=$!
for _ in $(seq 1 120); do grep -aq "$tag" "$out" && break; sleep 1; done
kill "$qpid" 2>/dev/null || true
wait "$qpid" 2>/dev/null || true
grep -a -m1 "$tag" "$out" || { echo "qemu_run.sh: no $tag line from QEMU:" >&2; cat "$out" >&2; exit 1; }
