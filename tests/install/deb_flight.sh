#!/bin/bash
# The Debian package as a user gets it: cpack -G DEB, unpack with dpkg-deb -x into a temp prefix,
# then from there every tool answers --version and --help with exit 0, the hover mission flies,
# an autonomous flight finds its network under <prefix>/share/canopy (not in the source tree),
# and a MAVLink session (node-mavlink) talks to the packaged canopy-fw.
#   deb_flight.sh SOURCE_DIR BUILD_DIR WORK_DIR NPM_DIR
set -euo pipefail
src=$1
build=$2
work=$3
npm=$4
for c in cpack dpkg-deb /usr/bin/python3; do
  if ! command -v "$c" >/dev/null 2>&1; then
    echo "skipped: $c is missing (cmake, dpkg and python3 packages)"
    exit 77
  fi
done
fail() { echo "FAIL: $*"; exit 1; }

rm -rf "$work"
mkdir -p "$work"
cpack -G DEB --config "$build/CPackConfig.cmake" -B "$work/pkg" >"$work/cpack.log" 2>&1 ||
  { tail -n 20 "$work/cpack.log"; fail "cpack -G DEB (every installed tool must be built first)"; }
debs=("$work"/pkg/canopy_*.deb)
[ -f "${debs[0]}" ] || fail "cpack made no canopy_*.deb in $work/pkg"
deb=${debs[0]}
depends=$(dpkg-deb -f "$deb" Depends)
echo "package: $(basename "$deb"), Depends: $depends"
for lib in libsimbody libncurses libstdc++; do
  [[ $depends == *"$lib"* ]] || fail "Depends does not declare $lib, which the tools link"
done
dpkg-deb -x "$deb" "$work/root"
prefix=$work/root/usr
version=$(dpkg-deb -f "$deb" Version)

tools=0
for t in "$prefix"/bin/*; do
  name=$(basename "$t")
  out=$("$t" --version) || fail "$name --version exited $?"
  [ "$out" = "$name (Canopy) $version" ] || fail "$name --version printed '$out'"
  help=$("$t" --help) || fail "$name --help exited $?"
  [[ $help == *usage* ]] || fail "$name --help printed no usage"
  tools=$((tools + 1))
done
[ "$tools" -ge 13 ] || fail "only $tools tools in $prefix/bin"
echo "$tools tools answer --version and --help"

# Nothing from the build: a bare environment, another working directory.
cd "$work"
run() { env -i PATH=/usr/bin:/bin HOME="$work" "$prefix/bin/canopy" run --quiet --speed max "$@"; }
run --script "$prefix/share/canopy/missions/hover.mission" --json "$work/hover.json" >"$work/hover.log" 2>&1 ||
  { tail -n 20 "$work/hover.log"; fail "canopy run hover.mission from the package exited non-zero"; }
run --autonomous --script "$prefix/share/canopy/missions/auto_short.mission" --json "$work/auto.json" \
  >"$work/auto.log" 2>&1 || { tail -n 20 "$work/auto.log"; fail "autonomous flight from the package"; }

/usr/bin/python3 - "$work" "$prefix" <<'PY'
import json, os, sys
work, prefix = sys.argv[1], sys.argv[2]
hover = json.load(open(os.path.join(work, "hover.json")))
steps = {s["command"]: s for s in hover["mission"]["steps"]}
problems = []
if not hover.get("ok"): problems.append("hover summary not ok")
for cmd in ("takeoff 2", "hold 30", "land"):
    if not steps.get(cmd, {}).get("completed"): problems.append(f"hover step '{cmd}' not completed")
if not hover.get("final_on_ground"): problems.append("hover did not end on the ground")
auto = json.load(open(os.path.join(work, "auto.json")))
def find_model(j):   # the summary's "model": the network file the launcher resolved
    if isinstance(j, dict):
        for k, v in j.items():
            r = v if k == "model" and isinstance(v, str) else find_model(v)
            if r: return r
    return ""
model = find_model(auto)
if not auto.get("ok"): problems.append("autonomous summary not ok")
if os.path.realpath(os.path.dirname(model)) != os.path.realpath(os.path.join(prefix, "share/canopy/nn/models")):
    problems.append(f"the network came from {model!r}, not from the package's share/canopy/nn/models")
for p in problems: print("FAIL:", p)
print(f"hover: {hover['sim_time_s']:.1f} s simulated, drift {steps['hold 30'].get('drift_m')} m; network: {model}")
sys.exit(1 if problems else 0)
PY
# A MAVLink session with the packaged canopy-fw: node-mavlink as the ground station (the test
# of tests/mavlink, sharing its npm folder; skipped with the reason when npm cannot provide it).
mavlink_rc=0
"$src/tests/mavlink/node_interop.sh" sitl_params.js "$npm" "$prefix/bin/canopy-fw" >"$work/mavlink.log" 2>&1 ||
  mavlink_rc=$?
case $mavlink_rc in
  0) echo "mavlink session with the packaged canopy-fw: $(tail -n 1 "$work/mavlink.log")" ;;
  77) echo "mavlink session skipped: $(head -n 1 "$work/mavlink.log")" ;;
  *) tail -n 20 "$work/mavlink.log"; fail "mavlink session with the packaged canopy-fw" ;;
esac
echo "1 passed, 0 failed"
