#!/usr/bin/env bash
# Rate-loop late starts with and without the f405 network, and the inference rate, in the
# board's scheduler on the emulated Cortex-M4 at the HIL clock (QEMU netduinoplus2,
# -icount shift=3: 8 ns per instruction). Builds bench/boards/f405_sched_main.cpp twice (with
# and without the network task), the shipped model embedded, and prints one SCHED line each
# plus the inference rate. Needs arm-none-eabi-g++, qemu-system-arm and a host build with
# mtrl-embed.   bench/boards/f405_sched.sh BUILD_DIR [MODEL]     e.g. bench/boards/f405_sched.sh build/sitl
# Environment: OPT=-O2 builds at -O2 instead of the image's -Os.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=$(cd "$1" && pwd)
model=${2:-$root/nn/models/f405_forest_int8.mtrl}
work=$build/f405_sched
mkdir -p "$work/gen"
"$build/nn/tools/mtrl-embed" --model "$model" --out "$work/gen/embedded_f405.hpp" --name F405Test >/dev/null
srcs=("$root/boards/matekf405/startup.cpp" "$root/bench/boards/f405_sched_main.cpp" "$root/nn/format/format.cpp"
      "$root/firmware/scheduler/scheduler.cpp" "$root/drivers/stm32/stm32.cpp")
for f in "$root"/nn/engine/*.cpp "$root"/nn/engine/reference/*.cpp "$root"/nn/engine/optimised/*_cortexm4_int8.cpp; do
  srcs+=("$f")
done
for net in 1 0; do
  arm-none-eabi-g++ -std=c++20 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 "${OPT:--Os}" \
    -fno-exceptions -fno-rtti -fno-threadsafe-statics -fno-use-cxa-atexit -DCANOPY_BOARD_PROVIDES_ASSERT \
    -DNETWORK=$net -imacros "$root/toolchains/arm-none-eabi-stdint.h" -DEIGEN_MAX_STATIC_ALIGN_BYTES=0 \
    -I"$root" -I"$work/gen" -T"$root/boards/matekf405/stm32f405.ld" -nostartfiles --specs=nano.specs \
    "${srcs[@]}" -o "$work/sched_$net.elf" 2> >(grep -v 'is not implemented and will always fail' >&2)
  timeout 300 qemu-system-arm -M netduinoplus2 -nographic -monitor none -icount shift=3,sleep=off \
    -kernel "$work/sched_$net.elf" > "$work/qemu_$net.txt" 2>&1 &
  qpid=$!
  for _ in $(seq 1 300); do grep -aq 'SCHED' "$work/qemu_$net.txt" && break; sleep 1; done
  kill "$qpid" 2>/dev/null || true
  wait "$qpid" 2>/dev/null || true
  line=$(grep -a 'SCHED' "$work/qemu_$net.txt" || true)
  [ -n "$line" ] || { echo "no result from QEMU:"; cat "$work/qemu_$net.txt"; exit 1; }
  echo "$line"
  case $line in *FAIL*) exit 1 ;; esac
  if [ "$net" = 1 ]; then
    echo "$line" | awk '{for (i = 1; i < NF; ++i) v[$i] = $(i + 1);
      printf "inference rate %.2f Hz of board time (%d in %.1f s), one unit per call, longest call %d us\n",
             v["inferences"] * 1e6 / v["elapsed_us"], v["inferences"], v["elapsed_us"] / 1e6, v["slice_max_us"]}'
  fi
done
