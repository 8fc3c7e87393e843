#!/bin/bash
# Logs made by canopy-ulog-synth (firmware/ulog + drivers/ulog_file), read back by a reader no
# one here wrote (npm @foxglove/ulog) and by `canopy log`; a kill -9, a file size limit and a
# failing sink. One case per ctest:
#   file_tests.sh CASE BIN_DIR NPM_DIR WORK_DIR
# Exit 0 pass, 1 fail, 77 skipped (the message names what is missing).
set -u
CASE=$1 BIN=$2 NPM_DIR=$3 WORK=$4
SYNTH=$BIN/canopy-ulog-synth
LOGTOOL=$BIN/canopy-log
HERE=$(cd "$(dirname "$0")" && pwd)
FOXGLOVE_VERSION='~2.3.2'
KILL_MARGIN_US=100000      # the file must reach the last reported progress minus this (see kill9)
mkdir -p "$WORK"
cd "$WORK" || exit 1

fail() { echo "FAIL: $*"; exit 1; }
need_foxglove() {
  command -v node >/dev/null || { echo "SKIP: node is not installed (Debian package nodejs)"; exit 77; }
  [ -f "$NPM_DIR/node_modules/@foxglove/ulog/package.json" ] ||
    { echo "SKIP: npm package @foxglove/ulog is not installed in $NPM_DIR (the registry was unreachable when ulog_npm_install ran)"; exit 77; }
}
foxglove() { node "$HERE/foxglove_check.cjs" "$NPM_DIR" "$@"; }

case $CASE in
npm_install)
  if [ -f "$NPM_DIR/node_modules/@foxglove/ulog/package.json" ]; then
    echo "@foxglove/ulog already in $NPM_DIR"; exit 0
  fi
  command -v npm >/dev/null || { echo "note: npm is not installed; the foxglove tests will skip"; exit 0; }
  mkdir -p "$NPM_DIR"
  if timeout 180 npm install --no-audit --no-fund --silent --prefix "$NPM_DIR" "@foxglove/ulog@$FOXGLOVE_VERSION"; then
    echo "installed @foxglove/ulog $(node -p "require('$NPM_DIR/node_modules/@foxglove/ulog/package.json').version" 2>/dev/null) in $NPM_DIR"
  else
    echo "note: npm could not install @foxglove/ulog (registry unreachable?); the foxglove tests will skip"
  fi
  exit 0 ;;

foxglove_full)
  need_foxglove
  "$SYNTH" --out full.ulg --seconds 10 --expect full.json > full.out || fail "canopy-ulog-synth exited $?"
  grep -q '"dropped_messages": 0,' full.out || fail "the synthetic flight dropped messages: $(tail -1 full.out)"
  foxglove full.ulg full.json || fail "@foxglove/ulog disagrees with what was logged" ;;

foxglove_truncated)
  need_foxglove
  "$SYNTH" --out t.ulg --seconds 4 --expect t.json > t.out || fail "canopy-ulog-synth exited $?"
  size=$(stat -c %s t.ulg)
  seed=${ULOG_TRUNCATE_SEED:-$((RANDOM))}
  RANDOM=$seed
  cut=$(( size / 10 + (RANDOM * 32768 + RANDOM) % (size - size / 10) ))
  echo "truncating $size bytes at byte $cut (ULOG_TRUNCATE_SEED=$seed)"
  head -c "$cut" t.ulg > cut.ulg
  "$LOGTOOL" info cut.ulg > cut.info 2> cut.err || fail "canopy log info exited $? on a truncated file: $(cat cut.err)"
  # A cut between two messages leaves a whole (shorter) log: then no warning is right.
  on_boundary=$(/usr/bin/python3 -c "
import struct, sys
d = open('t.ulg', 'rb').read(); pos = 16; cut = int(sys.argv[1])
while pos < cut: pos += 3 + struct.unpack_from('<H', d, pos)[0]
print(1 if pos == cut else 0)" "$cut")
  if [ "$on_boundary" = 1 ]; then
    grep -q "truncated" cut.err && fail "warned about a cut on a message boundary: $(cat cut.err)"
  else
    grep -q "warning: .*truncated" cut.err || fail "canopy log gave no truncation warning: $(cat cut.err)"
  fi
  grep -q "vehicle_attitude" cut.info || fail "canopy log info lists no topics for the truncated file"
  foxglove cut.ulg t.json --partial || fail "@foxglove/ulog could not read the truncated file" ;;

kill9)
  # The producer reports its board time every 100 ms; after kill -9 the file must hold data up
  # to the last report minus KILL_MARGIN_US, i.e. at most ~200 ms before the kill.
  "$SYNTH" --out k.ulg --seconds 60 --realtime > k.out &
  pid=$!
  for _ in $(seq 50); do grep -q started k.out && break; sleep 0.1; done
  grep -q started k.out || { kill -9 $pid; fail "canopy-ulog-synth did not start: $(cat k.out)"; }
  sleep 1.5
  kill -9 $pid
  wait $pid 2>/dev/null
  reported=$(grep '^t_us' k.out | tail -1 | cut -d' ' -f2)
  [ -n "$reported" ] || fail "no progress reported"
  "$LOGTOOL" csv k.ulg vehicle_attitude --out k.csv 2> k.err || fail "canopy log csv exited $?: $(cat k.err)"
  last=$(tail -1 k.csv | cut -d, -f1)
  echo "killed: last progress report t=$reported us, last vehicle_attitude in the file t=$last us"
  [ "$last" -ge $(( reported - KILL_MARGIN_US )) ] || fail "the file ends at $last us, the producer had reached $reported us"
  if [ -f "$NPM_DIR/node_modules/@foxglove/ulog/package.json" ] && command -v node >/dev/null; then
    node -e "
      const {ULog}=require('$NPM_DIR/node_modules/@foxglove/ulog');
      const {FileReader}=require('$NPM_DIR/node_modules/@foxglove/ulog/node.js');
      (async()=>{const u=new ULog(new FileReader('k.ulg'));await u.open();
        const n=[...u.dataMessageCounts().values()].reduce((a,b)=>a+b,0);
        console.log('foxglove reads '+n+' data messages'); process.exit(n>0?0:1);})()
        .catch(e=>{console.log(e.message);process.exit(1);});" || fail "@foxglove/ulog cannot read the killed log"
  else
    echo "note: @foxglove/ulog not installed; checked with canopy log only"
  fi ;;

file_size_limit)
  # 64 KiB file size limit (ulimit -f counts 1024-byte blocks): logging stops, the flight goes on.
  ( ulimit -f 64; exec "$SYNTH" --out f.ulg --seconds 5 ) > f.out 2>&1
  rc=$?
  cat f.out | tail -1
  [ $rc -eq 0 ] || fail "canopy-ulog-synth exited $rc under a file size limit (SIGXFSZ not handled?)"
  grep -q '"ticks": 5000,' f.out || fail "the producer did not run every tick"
  grep -q '"stop_reason": "log storage full"' f.out || fail "no 'log storage full' stop reason"
  grep -q '"sink_errors": 1,' f.out || fail "sink error not counted once"
  grep -q '"errno": "File too large"' f.out || fail "errno not kept"
  size=$(stat -c %s f.ulg)
  [ "$size" -le 65536 ] || fail "file is $size bytes, past the limit"
  "$LOGTOOL" info f.ulg > f.info 2> f.err || fail "canopy log cannot read the cut-off log: $(cat f.err)"
  grep -q "vehicle_attitude" f.info || fail "no topics in the cut-off log" ;;

failing_sink)
  "$SYNTH" --out s.ulg --seconds 5 --fail-after 50000 > s.out || fail "canopy-ulog-synth exited $?"
  tail -1 s.out
  grep -q '"ticks": 5000,' s.out || fail "the producer did not run every tick"
  grep -q '"stop_reason": "log storage full"' s.out || fail "no stop reason"
  [ "$(stat -c %s s.ulg)" -le 50000 ] || fail "wrote past the sink's budget" ;;

cli)
  "$SYNTH" --out c.ulg --seconds 3 > /dev/null || fail "canopy-ulog-synth exited $?"
  "$LOGTOOL" info c.ulg > c.info || fail "info exited $?"
  grep -qE "vehicle_attitude +750 +250.0" c.info || fail "info: vehicle_attitude not 750 messages at 250 Hz: $(grep attitude c.info)"
  grep -q "rate_roll_p = 0.18" c.info || fail "info: parameter change missing"
  grep -q "WARN   failsafe: battery low" c.info || fail "info: failsafe text missing"
  "$LOGTOOL" csv c.ulg vehicle_status --out st.csv 2>/dev/null || fail "csv exited $?"
  [ "$(head -1 st.csv)" = "timestamp,nav_state,arming_state,failsafe,failsafe_flags" ] || fail "csv header: $(head -1 st.csv)"
  [ "$(wc -l < st.csv)" -eq 31 ] || fail "csv: $(wc -l < st.csv) lines, want 31 (30 rows at 10 Hz)"
  "$LOGTOOL" csv c.ulg no_such_topic > /dev/null 2> e.err && fail "unknown topic accepted"
  grep -q "no topic 'no_such_topic'" e.err || fail "unknown topic message: $(cat e.err)"
  "$LOGTOOL" info missing.ulg 2> e.err && fail "missing file accepted"
  grep -q "cannot read missing.ulg" e.err || fail "missing file message: $(cat e.err)"
  echo "not a log" > junk.ulg
  "$LOGTOOL" info junk.ulg 2> e.err && fail "non-ULog file accepted"
  grep -q "not a ULog file" e.err || fail "non-ULog message: $(cat e.err)"
  # Corrupt 64 bytes in the middle: the reader skips to the next SYNC and says so.
  cp c.ulg bad.ulg
  size=$(stat -c %s bad.ulg)
  printf '\xff%.0s' $(seq 64) | dd of=bad.ulg bs=1 seek=$(( size / 2 )) conv=notrunc status=none
  "$LOGTOOL" info bad.ulg > bad.info 2> e.err || fail "corrupt file: exited $?: $(cat e.err)"
  grep -q "corrupt at byte" e.err || fail "no corruption warning: $(cat e.err)"
  grep -q "vehicle_attitude" bad.info || fail "corrupt file: no topics"
  # A log written by hand, PX4-style: a topic with a nested type is left out with a warning.
  /usr/bin/python3 - <<'PY'
import struct
def msg(t, body): return struct.pack('<HB', len(body), ord(t)) + body
out = bytes([0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35, 1]) + struct.pack('<Q', 0)
out += msg('B', bytes(40))
out += msg('F', b'inner:float a;') + msg('F', b'outer:uint64_t timestamp;inner[2] x;')
out += msg('F', b'plain:uint64_t timestamp;float v;')
out += msg('A', struct.pack('<BH', 0, 0) + b'outer') + msg('A', struct.pack('<BH', 0, 1) + b'plain')
for i in range(5):
    out += msg('D', struct.pack('<HQff', 0, 1000 * (i + 1), 1.0, 2.0))
    out += msg('D', struct.pack('<HQf', 1, 1000 * (i + 1), 0.5 * i))
open('nested.ulg', 'wb').write(out)
PY
  "$LOGTOOL" info nested.ulg > n.info 2> n.err || fail "nested: exited $?: $(cat n.err)"
  grep -q "topic 'outer' uses nested type 'inner'" n.err || fail "nested: no warning: $(cat n.err)"
  grep -qE "plain +5 " n.info || fail "nested: plain topic not read: $(cat n.info)"
  "$LOGTOOL" bogus c.ulg 2> /dev/null; [ $? -eq 2 ] || fail "bad usage did not exit 2"
  "$LOGTOOL" plot c.ulg --out plots > plots.out || fail "plot exited $?"
  for p in attitude rates motors position network; do
    [ -s "plots/$p.png" ] || fail "plot: no $p.png"
  done
  if [ -x "$BIN/canopy" ]; then
    "$BIN/canopy" log info c.ulg | grep -q vehicle_attitude || fail "'canopy log info' does not reach canopy-log"
  fi ;;

*) echo "unknown case $CASE"; exit 2 ;;
esac
echo "PASS: $CASE"
