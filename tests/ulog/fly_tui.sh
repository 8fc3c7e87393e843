#!/bin/bash
# `canopy fly`'s default flight log, driven through the TUI in a private tmux server: arm in
# altitude hold, climb a little, quit; logs/*.ulg must exist under the working directory and
# parse with `canopy log info` (vehicle_attitude logged, the mode change in the strings).
# usage: fly_tui.sh BIN_DIR WORK_DIR
set -u
BIN=$1
WORK=$2
CANOPY=$BIN/canopy
command -v tmux >/dev/null || { echo "SKIP: tmux is not installed (Debian package tmux)"; exit 77; }
[ -x "$CANOPY" ] && [ -x "$BIN/canopy-sim" ] && [ -x "$BIN/../boards/sitl/canopy-fw" ] ||
  { echo "SKIP: canopy, canopy-sim or canopy-fw is not built"; exit 77; }
rm -rf "$WORK" && mkdir -p "$WORK" && cd "$WORK" || exit 1
export TMPDIR=$WORK                # canopy fly keeps its run folder there
CLIMB_STEPS=13                     # 0.05 of throttle a key press, from 0
MIN_CLIMB_M=0.3                    # the height the log must show
SOCK=canopy-fly-test-$$            # our own tmux server, stopped by name on every path out
trap 'tmux -L "$SOCK" kill-server 2>/dev/null' EXIT
fail() { echo "FAIL: $*"; tmux -L "$SOCK" capture-pane -p -t fly 2>/dev/null | tail -20; exit 1; }

tmux -L "$SOCK" -f /dev/null new-session -d -s fly -x 120 -y 40 \
  "'$CANOPY' fly --mavlink off --bus local:canopy-fly-test-$$ 2> fly.err; echo \$? > rc.txt"
wait_for() {   # wait_for TEXT SECONDS: the pane shows TEXT
  local i
  for ((i = 0; i < $2 * 10; ++i)); do
    tmux -L "$SOCK" capture-pane -p -t fly 2>/dev/null | grep -q -- "$1" && return 0
    [ -f rc.txt ] && return 1
    sleep 0.1
  done
  return 1
}
keys() { tmux -L "$SOCK" send-keys -t fly "$@"; }
wait_for "disarmed" 10 || fail "the TUI never showed the vehicle (disarmed)"
sleep 4                              # gyro calibration and attitude settle before arming
keys 3; sleep 0.3; keys t
wait_for "ARMED" 5 || fail "the vehicle did not arm in althold"
for ((i = 0; i < CLIMB_STEPS; ++i)); do keys w; sleep 0.05; done   # throttle 0.65: above centre, climb
sleep 3
keys q
for ((i = 0; i < 100; ++i)); do [ -f rc.txt ] && break; sleep 0.1; done
[ -f rc.txt ] || fail "canopy fly did not exit 10 s after q"
[ "$(cat rc.txt)" = 0 ] || { cat fly.err; fail "canopy fly exited $(cat rc.txt)"; }
shopt -s nullglob
logs=(logs/*.ulg)
[ ${#logs[@]} -eq 1 ] || fail "expected one logs/*.ulg, found ${#logs[@]}"
[[ $(basename "${logs[0]}") =~ ^[0-9]{4}-[0-9]{2}-[0-9]{2}_[0-9]{2}-[0-9]{2}-[0-9]{2}\.ulg$ ]] ||
  fail "log name ${logs[0]} is not YYYY-MM-DD_HH-MM-SS.ulg"
"$CANOPY" log info "${logs[0]}" > info.txt 2>&1 || { cat info.txt; fail "canopy log info exited $?"; }
grep -q "vehicle_attitude" info.txt || { cat info.txt; fail "vehicle_attitude is not in the log"; }
grep -qi "althold" info.txt || { cat info.txt; fail "the mode change to althold is not in the log"; }
grep -q "arming: armed" info.txt || { cat info.txt; fail "arming is not in the log's strings"; }
"$CANOPY" log csv "${logs[0]}" vehicle_local_position --out pos.csv || fail "canopy log csv exited $?"
top=$(/usr/bin/python3 -c 'import csv,sys; print(max(float(r["dist_bottom"]) for r in csv.DictReader(open(sys.argv[1]))))' pos.csv) ||
  fail "pos.csv has no dist_bottom column"
/usr/bin/python3 -c 'import sys; sys.exit(0 if float(sys.argv[1]) >= float(sys.argv[2]) else 1)' "$top" "$MIN_CLIMB_M" ||
  fail "the log shows no climb: highest dist_bottom $top m (< $MIN_CLIMB_M m)"
echo "PASS: climbed to $top m; ${logs[0]} ($(stat -c %s "${logs[0]}") bytes) parses: $(grep -c . info.txt) lines of info"
