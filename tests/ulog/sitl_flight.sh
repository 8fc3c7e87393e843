#!/bin/bash
# canopy-fw's own flight log (--ulog), made by a real SITL flight (canopy run, hover mission)
# and read back by a reader no one here wrote (npm @foxglove/ulog). One case per ctest:
#   sitl_flight.sh CASE BIN_DIR NPM_DIR WORK_DIR SOURCE_DIR
#   hover:    every configured topic present with its fields, counts at the configured rates
#             (2 %), timestamps never backwards, parameters equal to the firmware's CLI `get`
#   kill9:    kill -9 of canopy-fw mid-flight: the file parses and reaches the simulator's last
#             step minus KILL_MARGIN_US
#   failsafe: the IMU stops mid-flight: the failsafe and its action are logged warnings
#   full:     the file size limit reached mid-flight: logging stops, says why, the mission flies
#   bad_path: a log path that cannot be created: a message naming it, non-zero exit, no flight
# Exit 0 pass, 1 fail, 77 skipped (the message names what is missing).
set -u
CASE=$1 BIN=$2 NPM_DIR=$3 WORK=$4 SRC=$5
CANOPY=$BIN/canopy
FW=$BIN/../boards/sitl/canopy-fw
HERE=$(cd "$(dirname "$0")" && pwd)
MISSION=$SRC/tests/integration/missions/hover.mission
KILL_MARGIN_US=200000      # the issue's bound: the file reaches the last 200 ms before the kill
KILL_AFTER_BYTES=270000    # ~4 s of the default profile (67.7 kB/s)
KILL_WAIT_S=30
mkdir -p "$WORK"
cd "$WORK" || exit 1
rm -f ./*.ulg ./*.json ./*.log ./*.csv

fail() { echo "FAIL: $*"; exit 1; }
need_foxglove() {
  command -v node >/dev/null || { echo "SKIP: node is not installed (Debian package nodejs)"; exit 77; }
  [ -f "$NPM_DIR/node_modules/@foxglove/ulog/package.json" ] ||
    { echo "SKIP: npm package @foxglove/ulog is not installed in $NPM_DIR (the registry was unreachable when ulog_npm_install ran)"; exit 77; }
}
[ -x "$CANOPY" ] && [ -x "$FW" ] || { echo "SKIP: canopy or canopy-fw is not built ($CANOPY, $FW)"; exit 77; }

# The firmware's own parameter listing: CLI `get` (all), then `get NAME` for each enum to learn
# its allowed names in index order (ULog logs an enum as its index, a bool as 0/1).
cli() {   # canopy-fw reads the lines, answers, and is stopped with SIGTERM (EOF does not stop it)
  local bus="ulogcli$$"
  printf '%s\n' "$@" > cli.in
  "$FW" --bus "local:$bus" --console stdio < cli.in 2>/dev/null &
  local pid=$!
  sleep 1
  kill -TERM $pid
  wait $pid
  local rc=$?
  rm -f "/dev/shm/canopy-bus-$bus"
  return $rc
}
param_listing() {   # -> params.json {name: number}
  cli get > get.txt || fail "canopy-fw get exited $?"
  enums=$(sed 's/^# //' get.txt | awk -F' = ' 'NF == 2 && $2 !~ /^-?[0-9.eE+-]+$/ && $2 != "ON" && $2 != "OFF" {print $1}')
  local cmds=()
  for e in $enums; do cmds+=("get $e"); done
  [ ${#cmds[@]} -eq 0 ] || cli "${cmds[@]}" > enums.txt || fail "canopy-fw get NAME exited $?"
  /usr/bin/python3 - <<'EOF' || fail "cannot read the firmware's parameter listing"
import json, re
values, allowed = {}, {}
for line in open('get.txt'):
    m = re.match(r'^(?:# )?([a-z0-9_]+) = (\S+)\s*$', line)
    if m: values[m.group(1)] = m.group(2)
try:
    name = None
    for line in open('enums.txt'):
        m = re.match(r'^(?:# )?([a-z0-9_]+) = ', line)
        if m: name = m.group(1)
        m = re.match(r'^\s+enum, default \S+, allowed (.*)$', line)
        if m and name: allowed[name] = [a.strip() for a in m.group(1).split(',')]
except FileNotFoundError:
    pass
out = {}
for k, v in values.items():
    if v in ('ON', 'OFF'): out[k] = 1 if v == 'ON' else 0
    elif k in allowed: out[k] = allowed[k].index(v)
    else: out[k] = float(v)
assert len(out) > 20, 'only %d parameters listed' % len(out)
json.dump(out, open('params.json', 'w'))
print('firmware lists %d parameters' % len(out))
EOF
}

case $CASE in
hover)
  need_foxglove
  param_listing
  "$CANOPY" run --script "$MISSION" --json h.json --ulog h.ulg --quiet || fail "canopy run exited $?: $(tail -3 h.json.fw.log)"
  # The expectation: topics, rates and fields the firmware says it configured (--summary), the
  # parameters from its CLI. Topics published on change (vehicle state, failsafes, saturation),
  # only while learning (the hover thrust estimate) or only in autonomous flight are checked as
  # "at most the rate"; every other topic at its rate over the whole flight.
  /usr/bin/python3 - <<'EOF' || fail "bad summary"
import json
j = json.load(open('h.json'))
u = j['firmware']['ulog']
assert u['dropped_messages'] == 0 and u['stop_reason'] == '', u
on_change = {'vehicle_status', 'failsafe_flags', 'control_allocator_status', 'guidance_setpoint', 'network_output',
             'hover_thrust_estimate'}
topics = {}
for name, t in u['topics'].items():
    if t['rate_hz'] == 0:
        topics[name] = {'rate_hz': 1000, 'fields': t['fields'], 'count': 'at_most'}
        continue
    mode = 'at_most' if name in on_change else 'rate'
    topics[name] = {'rate_hz': t['rate_hz'], 'fields': t['fields'], 'count': mode}
assert len(topics) >= 15, sorted(topics)
seconds = j['firmware']['shutdown']['sim_time_s']
json.dump({'seconds': seconds, 'topics': topics, 'params': json.load(open('params.json'))}, open('expect.json', 'w'))
print('%d topics over %.3f s, %d bytes' % (len(topics), seconds, u['bytes']))
EOF
  node "$HERE/foxglove_check.cjs" "$NPM_DIR" h.ulg expect.json || fail "@foxglove/ulog disagrees with the firmware"
  "$BIN/canopy-log" info h.ulg > info.txt || fail "canopy log info exited $?"
  for s in "arming: armed_flying" "mode: althold" "mode: poshold" "arming: disarmed"; do
    grep -q "$s" info.txt || fail "no logged string '$s' in the flight log: $(grep -A12 'log messages' info.txt)"
  done ;;

kill9)
  need_foxglove
  "$CANOPY" run --script "$MISSION" --json k.json --csv k.csv --ulog k.ulg --speed realtime --quiet > run.out 2>&1 &
  run=$!
  # Until the log holds ~4 s of flight (armed and climbing: the mission arms at 3 s), whatever
  # the host's speed; at most KILL_WAIT_S.
  for _ in $(seq $((KILL_WAIT_S * 10))); do
    [ "$(stat -c %s k.ulg 2>/dev/null || echo 0)" -ge $KILL_AFTER_BYTES ] && break
    sleep 0.1
  done
  fw=$(pgrep -P $run -x canopy-fw)
  [ -n "$fw" ] || { kill $run; fail "no canopy-fw child of canopy run"; }
  kill -9 "$fw"
  wait $run
  # Lockstep: the simulator cannot step past the firmware's last RawCommand, so its track's last
  # row is (at most one CSV period before) the moment of the kill.
  /usr/bin/python3 - "$KILL_MARGIN_US" <<'EOF' || fail "kill -9 lost more than the last 200 ms"
import csv, struct, sys
margin = int(sys.argv[1])
rows = list(csv.DictReader(open('k.csv')))
sim_end_us = int(float(rows[-1]['t_s']) * 1e6)
d = open('k.ulg', 'rb').read()
pos, last = 16, 0
while pos + 3 <= len(d):
    size, kind = struct.unpack_from('<HB', d, pos)
    if pos + 3 + size > len(d): break
    if kind == ord('D'): last = max(last, struct.unpack_from('<Q', d, pos + 5)[0])
    pos += 3 + size
print('simulator stopped at %.3f s; the log reaches %.3f s (%d of %d bytes whole)' % (sim_end_us * 1e-6, last * 1e-6, pos, len(d)))
assert sim_end_us > 3.5e6, 'the flight was killed before take-off: %d us' % sim_end_us
assert last >= sim_end_us - margin, 'log ends %d us before the kill' % (sim_end_us - last)
EOF
  echo '{"seconds": 1, "topics": {}, "params": {}}' > none.json
  node "$HERE/foxglove_check.cjs" "$NPM_DIR" k.ulg none.json > fox.out 2>&1
  grep -q "^foxglove: k.ulg" fox.out && ! grep -q "^FAIL" fox.out ||
    fail "@foxglove/ulog could not read the killed flight's log: $(cat fox.out)" ;;

failsafe)
  # The IMU stops at 14 s: the failsafe and its action are logged as warnings, in order.
  "$CANOPY" run --script "$SRC/tests/integration/missions/failsafe.mission" --json s.json --ulog s.ulg --quiet \
    -- --fault imu-stop@14 || fail "canopy run exited $?"
  "$BIN/canopy-log" info s.ulg > info.txt || fail "canopy log info exited $?"
  sed -n '/log messages/,$p' info.txt
  grep -A20 'log messages' info.txt | grep -E 'WARN +failsafe' | head -2 | tr -s ' ' > warn.txt
  grep -q "WARN failsafe sensor_timeout: active" warn.txt && grep -q "WARN failsafe action: level_descend" warn.txt ||
    fail "no failsafe warnings in the log" ;;

full)
  # A file size limit (the disk filling up) 1 MiB into the flight: logging stops and says why,
  # the mission is still flown.
  ( ulimit -f 1024; "$CANOPY" run --script "$MISSION" --json f.json --ulog f.ulg --quiet ) ||
    fail "canopy run exited $? when the log filled up: $(tail -3 f.json.fw.log)"
  grep -q "ulog f.ulg: logging stopped: log storage full (File too large); the vehicle flies on" f.json.fw.log ||
    fail "canopy-fw did not say why logging stopped: $(grep ulog f.json.fw.log)"
  /usr/bin/python3 - <<'EOF' || fail "the summary does not say logging stopped, or the mission was not flown"
import json, os
j = json.load(open('f.json'))
u = j['firmware']['ulog']
print('%s: %s, %d sink errors, %d bytes logged' % (u['state'], u['stop_reason'], u['sink_errors'], u['bytes']))
assert j['ok'] and j['mission']['done'], 'the mission was not flown'
assert u['stop_reason'] == 'log storage full' and u['sink_errors'] >= 1 and u['state'] == 'stopped', u
size = os.path.getsize('f.ulg')  # a write cut at the limit leaves part of its bytes
assert u['bytes'] <= size <= 1024 * 1024, (size, u['bytes'])
EOF
  ;;

bad_path)
  out=$("$CANOPY" run --script "$MISSION" --json b.json --ulog /nonexistent-dir/x.ulg --quiet 2>&1)
  rc=$?
  [ $rc -ne 0 ] || fail "exit 0 with an unwritable log path"
  echo "$out" | grep -q "/nonexistent-dir/x.ulg: cannot create: No such file or directory" ||
    fail "the message does not name the path and the cause: $out"
  [ ! -e b.json.sim.log ] || fail "the flight started anyway"
  out=$("$FW" --bus local:ulogbad$$ --console none --ulog /nonexistent-dir/x.ulg 2>&1)
  rc=$?
  rm -f "/dev/shm/canopy-bus-ulogbad$$"
  [ $rc -ne 0 ] || fail "canopy-fw exit 0 with an unwritable log path"
  echo "$out" | grep -q "error: --ulog /nonexistent-dir/x.ulg: cannot create" || fail "canopy-fw: $out" ;;

*) fail "unknown case $CASE" ;;
esac
echo "PASS $CASE"
