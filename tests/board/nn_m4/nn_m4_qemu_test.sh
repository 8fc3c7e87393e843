#!/usr/bin/env bash
# ctest board_nn_f405_qemu_matches_host: f405-preset int8 inference on a generated 64x64 frame,
# cross-built for the Cortex-M4 (the engine's Cortex-M4 kernels and its int8 reference) and run
# in QEMU netduinoplus2 (STM32F405): every layer's tensor and the outputs must equal the host
# reference's bit for bit. Runs bench/nn/m4_qemu.sh unchanged (it builds the M4 program, boots
# it and compares); this wrapper only checks the prerequisites and skips with exit 77 and a
# message naming what is missing.
#   tests/board/nn_m4/nn_m4_qemu_test.sh HOST_BUILD_DIR
set -uo pipefail
kSkip=77
root=$(cd "$(dirname "$0")/../../.." && pwd)
build=${1:?usage: nn_m4_qemu_test.sh HOST_BUILD_DIR}
for tool in arm-none-eabi-g++ arm-none-eabi-size qemu-system-arm; do
  if ! command -v "$tool" >/dev/null 2>&1; then
    echo "SKIP: $tool not found on PATH (needed to cross-build and boot the Cortex-M4 inference)"
    exit $kSkip
  fi
done
for t in mtrl-random-model mtrl-embed mtrl-infer mtrl-describe; do
  if [ ! -x "$build/nn/tools/$t" ]; then
    echo "SKIP: $build/nn/tools/$t not built (build the nn tools in this build directory first)"
    exit $kSkip
  fi
done
out=$("$root/bench/nn/m4_qemu.sh" "$build" 2>&1)
rc=$?
echo "$out"
if [ $rc -ne 0 ]; then
  echo "FAIL: bench/nn/m4_qemu.sh exited $rc"
  exit 1
fi
# The script's exit status already says bit-identical; check its verdict line as well, so a
# change in the script's reporting cannot turn this test into a silent pass.
if ! grep -q '^every layer and the outputs: bit-identical' <<<"$out"; then
  echo "FAIL: no 'bit-identical' verdict from the Cortex-M4 comparison"
  exit 1
fi
echo "PASS: Cortex-M4 (QEMU) f405 int8 layers and outputs are bit-identical to the host reference"
