#!/usr/bin/env bash
# The f405 int8 network on a Cortex-M4 (QEMU netduinoplus2 = STM32F405, the engine's Cortex-M4
# kernels: SXTB16 + SMLAD): cross-builds bench/nn/m4_qemu_main.cpp with a random f405 model
# embedded in flash, boots it under `qemu-system-arm -icount shift=0` and checks
#   - every layer's tensor (input, 6 layer outputs and the head accumulators per tower) of the
#     optimised engine == the int8 reference engine on the M4 == the host reference
#     (`mtrl-infer --dump`), by FNV-1a hash;
#   - the seven outputs are bit-identical to the host's;
# then prints executed instructions per layer and per inference (SysTick ticks calibrated
# against a 4,000,000-instruction loop in the same run). Exit 0 only if everything matches.
# Needs arm-none-eabi-g++, qemu-system-arm and a host build with the nn tools.
#   bench/nn/m4_qemu.sh BUILD_DIR [cortexm4|optimised]     e.g. bench/nn/m4_qemu.sh build/sitl
# The second argument picks the kernel family (default cortexm4, what the board builds;
# `optimised` = the portable loops the M4 ran before, for comparison).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=$(cd "$1" && pwd)
family=${2:-cortexm4}
case $family in
  cortexm4|optimised) ;;
  *) echo "m4_qemu.sh: unknown kernel family '$family' (cortexm4 or optimised)" >&2; exit 2 ;;
esac
work=$build/m4_qemu/$family
tools=$build/nn/tools
mkdir -p "$work/gen"
"$tools/mtrl-random-model" --preset f405 --kind int8 --seed 9 --out "$work/f405.mtrl" >/dev/null
"$tools/mtrl-embed" --model "$work/f405.mtrl" --out "$work/gen/embedded_f405.hpp" --name F405Test >/dev/null
srcs=("$root/boards/matekf405/startup.cpp" "$root/bench/nn/m4_qemu_main.cpp" "$root/nn/format/format.cpp")
for f in "$root"/nn/engine/*.cpp "$root"/nn/engine/reference/*.cpp "$root"/nn/engine/optimised/*_"$family"_int8.cpp; do
  srcs+=("$f")
done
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
grep -aq 'ARMOUT' "$work/qemu.txt" || { echo "no result from QEMU:"; cat "$work/qemu.txt"; exit 1; }
/usr/bin/python3 - "$work" "$tools" <<'PY'
import json, struct, subprocess, sys
work, tools = sys.argv[1], sys.argv[2]
lines = [l.split() for l in open(work + "/qemu.txt", errors="replace").read().splitlines()]
bgr = bytes(((i * 7919) >> 5) & 0xFF for i in range(64 * 64 * 3))
rgb = bytearray(len(bgr))
rgb[0::3], rgb[1::3], rgb[2::3] = bgr[2::3], bgr[1::3], bgr[0::3]
open(work + "/frame.ppm", "wb").write(b"P6\n64 64\n255\n" + bytes(rgb))
subprocess.check_call([tools + "/mtrl-infer", "--model", work + "/f405.mtrl", "--image",
                       work + "/frame.ppm", "--dump", work + "/dump"], stdout=subprocess.DEVNULL)
out = json.loads(subprocess.check_output([tools + "/mtrl-infer", "--model", work + "/f405.mtrl",
                                          "--image", work + "/frame.ppm", "--json"]))
towers, layers = ["pos", "rot"], ["conv1", "conv2", "conv3", "fc1", "fc2", "fc3", "head"]

def npy_fnv(path):  # FNV-1a of a .npy file's data (format 1.0: 10-byte preamble + header)
    raw = open(path, "rb").read()
    data = raw[10 + struct.unpack("<H", raw[8:10])[0]:]
    h = 2166136261
    for b in data:
        h = ((h ^ b) * 16777619) & 0xFFFFFFFF
    return h

ok = True
hashes = [l for l in lines if l and l[0] == "HASH"]
if len(hashes) != 15:
    print("FAIL: %d HASH lines from the M4 (expected 15)" % len(hashes)); ok = False
for _, t, l, stage, ref, opt in hashes:
    t, l = int(t) - 1, int(l) - 1
    name = "input" if t < 0 else "%s.%s.%s" % (towers[t], layers[l], stage)
    host = npy_fnv("%s/dump/%s.npy" % (work, name))
    same = int(ref, 16) == host and int(opt, 16) == host
    ok = ok and same
    print("layer %-14s host %08x  m4 reference %s  m4 optimised %s  %s"
          % (name, host, ref, opt, "equal" if same else "DIFFERENT"))
arm_line = next(l for l in lines if l and l[0] == "ARMOUT")
names = ["x", "y", "z", "qw", "qx", "qy", "qz"]
arm = [struct.unpack("<f", struct.pack("<I", int(h, 16)))[0] for h in arm_line[1:8]]
host = [struct.unpack("<f", struct.pack("<f", out["outputs"][n]))[0] for n in names]
same = all(a == h for a, h in zip(arm, host))
ok = ok and same
spin, run, start = int(arm_line[9], 16), int(arm_line[11], 16), int(arm_line[13], 16)
per_insn = spin / 4.0e6
print("cortex-m4 outputs:", " ".join("%s=%.6g" % (n, v) for n, v in zip(names, arm)))
print("host (%s):" % out["engine"], "bit-identical" if same else "DIFFERENT: %r" % host)
describe = json.loads(subprocess.check_output([tools + "/mtrl-describe", "--preset", "f405", "--json"]))
preset = next(p for p in describe["presets"] if p["name"] == "f405") if "presets" in describe else describe
macs = {}
for tw in preset["towers"]:
    for ly in tw["layers"]:
        macs[(tw["prefix"], ly["name"])] = ly["macs"]
units = {(int(l[1]), int(l[2])): (l[3], int(l[5], 16) / per_insn) for l in lines if l and l[0] == "UNIT"}
layer_ticks = {(int(l[1]), int(l[2])): int(l[3], 16) for l in lines if l and l[0] == "LAYER"}
print("per layer (instructions inside one run(), between the observer's calls; units and the longest")
print("unit from a job stepped one unit at a time, step(0)):")
print("%-10s %10s %12s %8s %6s %13s" % ("layer", "MACs", "instructions", "per MAC", "units", "longest unit"))
for t in range(2):
    for l in range(7):
        key = (towers[t], layers[l])
        ins = layer_ticks[(t, l)] / per_insn
        n, longest = units[(t, l)]
        print("%-10s %10d %12.0f %8.3f %6s %13.0f" % (".".join(key), macs[key], ins, ins / macs[key], n, longest))
inp = next(l for l in lines if l and l[0] == "INPUT")
print("input quantisation: %.0f instructions in one run(); %s step() units (0: in start(), %.0f"
      " instructions), longest %.0f" % (layer_ticks[(-1, -1)] / per_insn, inp[1], start / per_insn,
                                        int(inp[3], 16) / per_insn))
total_macs = sum(macs.values())
_, budget, slices, longest, verdict = next(l for l in lines if l and l[0] == "SLICE")
print("step(%s) (max_unit_macs): %s slices, longest %.0f instructions; stepped and sliced outputs %s"
      " the one-shot run's" % (budget, slices, int(longest, 16) / per_insn, verdict))
ok = ok and verdict == "same"
print("instructions per f405 inference on Cortex-M4: %.0f (%.3f per MAC; SysTick %d ticks, %.3f ticks/instruction)"
      % (run / per_insn, run / per_insn / total_macs, run, per_insn))
print("every layer and the outputs: " + ("bit-identical" if ok else "MISMATCH"))
sys.exit(0 if ok else 1)
PY
