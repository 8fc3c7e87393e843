#!/bin/sh
# `canopy sitl`: prints its MAVLink and CLI endpoints, holds the default ground-station port
# (a second vehicle says it is taken and runs without MAVLink), answers the CLI, and stops
# cleanly on SIGTERM (exit 0, its bus segment removed).
#   canopy_sitl.sh CANOPY
set -u
canopy=$1
tmp=$(mktemp -d)
a= b=
trap 'kill $a $b 2>/dev/null; rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*"; cat "$tmp"/a.out "$tmp"/a.err "$tmp"/b.out 2>/dev/null; exit 1; }
wait_for() {   # FILE PATTERN: up to 10 s
  i=0
  while ! grep -q "$2" "$1" 2>/dev/null; do
    i=$((i + 1)); [ $i -gt 100 ] && return 1; sleep 0.1
  done
}
TMPDIR=$tmp "$canopy" sitl >"$tmp/a.out" 2>"$tmp/a.err" & a=$!
wait_for "$tmp/a.out" "Ctrl-C stops" || fail "first canopy sitl printed no endpoints"
grep -q "CLI: socat - UNIX-CONNECT:" "$tmp/a.out" || fail "no CLI endpoint"
if grep -q "mavlink udp 127.0.0.1:14580 -> ground station 127.0.0.1:14550" "$tmp/a.out"; then
  TMPDIR=$tmp "$canopy" sitl >"$tmp/b.out" 2>"$tmp/b.err" & b=$!
  wait_for "$tmp/b.out" "Ctrl-C stops" || fail "second canopy sitl printed no endpoints"
  grep -q "mavlink off: 127.0.0.1:14580 is taken" "$tmp/b.out" || fail "second vehicle did not say the port is taken"
  kill -TERM $b; wait $b; rb=$?
  [ $rb -eq 0 ] || fail "second canopy sitl exited $rb on SIGTERM"
else
  grep -q "mavlink off: 127.0.0.1:14580 is taken" "$tmp/a.out" || fail "neither the port nor why not"
  echo "note: 127.0.0.1:14580 is in use outside this test; the second-vehicle check is skipped"
fi
sock=$(sed -n 's/.*UNIX-CONNECT:\([^ ]*\).*/\1/p' "$tmp/a.out")
bus=$(sed -n 's/.*bus local:\([^;]*\);.*/\1/p' "$tmp/a.out")
[ -S "$sock" ] || fail "CLI socket $sock missing"
[ -e "/dev/shm/canopy-bus-$bus" ] || fail "bus segment for $bus missing while running"
kill -TERM $a; wait $a; ra=$?
[ $ra -eq 0 ] || fail "canopy sitl exited $ra on SIGTERM"
[ ! -e "/dev/shm/canopy-bus-$bus" ] || fail "bus segment /dev/shm/canopy-bus-$bus left behind"
"$canopy" sitl --mavlink bogus >/dev/null 2>"$tmp/c.err"; rc=$?
[ $rc -eq 2 ] && grep -q "expected off or udp:" "$tmp/c.err" || fail "--mavlink bogus: exit $rc, $(cat "$tmp/c.err")"
echo "canopy sitl: endpoints, port ownership, SIGTERM exit 0, no bus left"
