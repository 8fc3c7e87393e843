#!/bin/bash
# The logger on a Cortex-M4: builds m4_log_main.cpp for the STM32F405 with arm-none-eabi-g++,
# runs it in QEMU (netduinoplus2), rebuilds the .ulg from the hex it streams over USART1 and
# reads it with @foxglove/ulog (foxglove_check.cjs) against what the host writer's expectation
# says for the same flight (canopy-ulog-synth --seconds 1 --expect).
#   m4_qemu_log.sh BIN_DIR NPM_DIR WORK_DIR     exit 0 pass, 1 fail, 77 skipped
set -u
BIN=$1 NPM_DIR=$2 WORK=$3
root=$(cd "$(dirname "$0")/../.." && pwd)
HERE=$root/tests/ulog
QEMU_TIMEOUT_S=60
mkdir -p "$WORK" && cd "$WORK" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
for tool in arm-none-eabi-g++ qemu-system-arm node; do
  command -v $tool >/dev/null || { echo "SKIP: $tool is not installed"; exit 77; }
done
[ -f "$NPM_DIR/node_modules/@foxglove/ulog/package.json" ] ||
  { echo "SKIP: npm package @foxglove/ulog is not installed in $NPM_DIR (registry unreachable when ulog_npm_install ran)"; exit 77; }
arm-none-eabi-g++ -std=c++20 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -O2 \
  -fno-exceptions -fno-rtti -fno-threadsafe-statics -fno-use-cxa-atexit -DCANOPY_BOARD_PROVIDES_ASSERT \
  -imacros "$root/toolchains/arm-none-eabi-stdint.h" -I"$root" \
  -T"$root/boards/matekf405/stm32f405.ld" -nostartfiles --specs=nano.specs \
  "$root/boards/matekf405/startup.cpp" "$HERE/m4_log_main.cpp" \
  "$root/firmware/ulog/ulog.cpp" "$root/firmware/params/params.cpp" \
  -o ulog_m4.elf 2> >(grep -v 'is not implemented and will always fail' >&2) || fail "arm-none-eabi-g++ failed"
timeout $QEMU_TIMEOUT_S qemu-system-arm -M netduinoplus2 -nographic -monitor none \
  -kernel ulog_m4.elf > qemu.txt 2>&1 &
qpid=$!
for _ in $(seq 1 $QEMU_TIMEOUT_S); do grep -qa 'ULOGEND\|ULOGFAIL' qemu.txt && break; sleep 1; done
kill $qpid 2>/dev/null; wait $qpid 2>/dev/null
grep -qa ULOGEND qemu.txt || fail "no log from QEMU: $(tail -c 300 qemu.txt)"
/usr/bin/python3 - <<'PY' || exit 1
import sys
lines = open('qemu.txt', 'rb').read().decode('ascii', 'replace').splitlines()
data = bytes.fromhex(''.join(l.split()[1] for l in lines if l.startswith('ULOGHEX ')))
end = [l for l in lines if l.startswith('ULOGEND ')][0].split(None, 3)
size, dropped, reason = int(end[1], 16), int(end[2], 16), end[3]
print('cortex-m4 log: %d bytes, %d dropped, stop reason %s' % (size, dropped, reason))
if len(data) != size or dropped != 0 or reason != 'none':
    print('FAIL: streamed %d of %d bytes, %d dropped, stop reason %s' % (len(data), size, dropped, reason))
    sys.exit(1)
open('m4.ulg', 'wb').write(data)
PY
"$BIN/canopy-ulog-synth" --out host.ulg --seconds 1 --expect m4.json > /dev/null || fail "canopy-ulog-synth failed"
node "$HERE/foxglove_check.cjs" "$NPM_DIR" m4.ulg m4.json || fail "@foxglove/ulog disagrees with the M4's log"
"$BIN/canopy-log" info m4.ulg > m4.info 2> m4.err || fail "canopy log info: $(cat m4.err)"
grep -q "rate_roll_p = 0.18" m4.info || fail "the M4's parameter change is missing"
grep -q "ver_hw=MATEKF405" m4.info || fail "info ver_hw missing"
echo "PASS: m4_qemu_log"
