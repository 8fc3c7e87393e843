#!/bin/sh
# The MatekF405 image's rate loop across a MAVLink session on its console USART, in QEMU under
# the instruction-counted clock (board time stands for the M4's): node-mavlink hands the port
# to MAVLink, reads the whole parameter list, lets the streams run, is refused ARM, falls silent;
# the CLI's `tasks` table then says how many 1 kHz chain starts were late. Results in
# docs/performance.md ("F405 serial link").
#   bench/mavlink/f405_serial_load.sh [ELF] [NPM_DIR]
# NPM_DIR holds node-mavlink 2.3.x (the mavlink tests install it: build/sitl/tests/mavlink/npm).
set -u
here=$(cd "$(dirname "$0")" && pwd)
root=$here/../..
elf=${1:-$root/build/matekf405/boards/matekf405/canopy_matekf405.elf}
npm=${2:-$root/build/sitl/tests/mavlink/npm}
[ -d "$npm/node_modules/node-mavlink" ] ||
  { echo "no node-mavlink in $npm (ctest --preset sitl -R mavlink_node_interop installs it)"; exit 77; }
NODE_PATH="$npm/node_modules" exec node "$root/tests/mavlink/f405_qemu.js" qemu-system-arm "$elf" --icount
