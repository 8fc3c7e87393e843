#!/usr/bin/env bash
# One f405 int8 inference on a Cortex-M4 (QEMU netduinoplus2 = STM32F405, portable kernels with
# SMLAD): checks the outputs are bit-identical to the host engine and counts instructions
# (QEMU -icount shift=0, SysTick calibrated in the same run). Needs arm-none-eabi-g++,
# qemu-system-arm and a host build with the nn tools.
#   bench/nn/m4_qemu.sh BUILD_DIR     e.g. bench/nn/m4_qemu.sh build/nn
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=$(cd "$1" && pwd)
work=$build/m4_qemu
tools=$build/nn/tools
mkdir -p "$work/gen"
"$tools/mtrl-random-model" --preset f405 --kind int8 --seed 9 --out "$work/f405.mtrl" >/dev/null
"$tools/mtrl-embed" --model "$work/f405.mtrl" --out "$work/gen/embedded_f405.hpp" --name F405Test >/dev/null
srcs=("$root/boards/matekf405/startup.cpp" "$root/bench/nn/m4_qemu_main.cpp" "$root/nn/format/format.cpp")
for f in "$root"/nn/engine/*.cpp "$root"/nn/engine/reference/*.cpp "$root"/nn/engine/optimised/*.cpp; do srcs+=("$f"); done
arm-none-eabi-g++ -std=c++20 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -O2 \
  -fno-exceptions -fno-rtti -DCANOPY_BOARD_PROVIDES_ASSERT -I"$root" -I"$work/gen" \
  -T"$root/boards/matekf405/stm32f405.ld" -nostartfiles --specs=nano.specs "${srcs[@]}" \
  -o "$work/nn_m4.elf" 2> >(grep -v 'is not implemented and will always fail' >&2)
arm-none-eabi-size "$work/nn_m4.elf"
timeout 300 qemu-system-arm -M netduinoplus2 -nographic -monitor none -icount shift=0 \
  -kernel "$work/nn_m4.elf" > "$work/qemu.txt" 2>&1 &
qpid=$!
for _ in $(seq 1 300); do grep -q 'ARMOUT\|FAIL' "$work/qemu.txt" && break; sleep 1; done
kill "$qpid" 2>/dev/null || true
line=$(grep -a 'ARMOUT' "$work/qemu.txt") || { echo "no result from QEMU:"; cat "$work/qemu.txt"; exit 1; }
/usr/bin/python3 - "$work" "$tools" "$line" <<'PY'
import json, struct, subprocess, sys
work, tools, line = sys.argv[1], sys.argv[2], sys.argv[3].split()
bgr = bytes(((i * 7919) >> 5) & 0xFF for i in range(64 * 64 * 3))
rgb = bytearray(len(bgr))
rgb[0::3], rgb[1::3], rgb[2::3] = bgr[2::3], bgr[1::3], bgr[0::3]
open(work + "/frame.ppm", "wb").write(b"P6\n64 64\n255\n" + bytes(rgb))
out = json.loads(subprocess.check_output([tools + "/mtrl-infer", "--model", work + "/f405.mtrl",
                                          "--image", work + "/frame.ppm", "--json"]))
names = ["x", "y", "z", "qw", "qx", "qy", "qz"]
arm = [struct.unpack("<f", struct.pack("<I", int(h, 16)))[0] for h in line[1:8]]
host = [struct.unpack("<f", struct.pack("<f", out["outputs"][n]))[0] for n in names]
same = all(a == h for a, h in zip(arm, host))
spin, run = int(line[9], 16), int(line[11], 16)
per_insn = spin / 4.0e6
print("cortex-m4 outputs:", " ".join("%s=%.6g" % (n, v) for n, v in zip(names, arm)))
print("host (%s):" % out["engine"], "bit-identical" if same else "DIFFERENT: %r" % host)
print("instructions per f405 inference on Cortex-M4: %.0f (%.2f per MAC; SysTick %d ticks, %.3f ticks/instruction)"
      % (run / per_insn, run / per_insn / 16829936, run, per_insn))
sys.exit(0 if same else 1)
PY
