#!/usr/bin/env bash
# The 1 ms FlightCore step of this tree against the core before issue 21 (tasks sharing one
# struct, commit 0773a23), measured in one run: CPU time (Google Benchmark, the two binaries
# alternately, RUNS times each) and instructions (callgrind, difference of 7000 and 2000 steps),
# total and per task. The old core is exported from git into WORK_DIR/old with this
# bench/flight copied in and built there (sitl flags, only the two bench targets).
# Needs git, valgrind, python3 and a configured build/sitl.
#   bench/flight/compare.sh WORK_DIR [RUNS]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
[[ $# -ge 1 ]] || { echo "usage: bench/flight/compare.sh WORK_DIR [RUNS]" >&2; exit 2; }
runs=${2:-3}
[[ $runs =~ ^[1-9][0-9]*$ ]] || { echo "compare.sh: RUNS '$runs' is not a positive count" >&2; exit 2; }
for tool in git valgrind callgrind_annotate; do
  command -v "$tool" > /dev/null || { echo "compare.sh: $tool not found" >&2; exit 2; }
done
old_commit=0773a23
mkdir -p "$1"
work=$(cd "$1" && pwd)

# This tree.
cmake --build "$root/build/sitl" -j2 --target flight_step_bench flight_steps > "$work/new_build.log"
new_dir="$root/build/sitl/bench/flight"
# The old core.
if [[ ! -x "$work/old/build/bench/flight/flight_steps" ]]; then
  rm -rf "$work/old" && mkdir -p "$work/old/src"
  git -C "$root" archive "$old_commit" | tar -x -C "$work/old/src"
  cp -r "$root/bench/flight" "$work/old/src/bench/"
  cmake -S "$work/old/src" -B "$work/old/build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCANOPY_BOARD=sitl > "$work/old_build.log"
  cmake --build "$work/old/build" -j2 --target flight_step_bench flight_steps >> "$work/old_build.log"
fi
old_dir="$work/old/build/bench/flight"

echo "CPU time per step (ns, Google Benchmark), load $(cut -d' ' -f1-3 /proc/loadavg):"
for i in $(seq 1 "$runs"); do
  for v in old new; do
    dir=$old_dir; [[ $v == new ]] && dir=$new_dir
    ns=$("$dir/flight_step_bench" --benchmark_min_time=1 2> /dev/null |
         awk '/^FlightCoreStep/ {print $4}')
    echo "  run $i $v $ns"
    echo "$v $ns" >> "$work/cpu.txt.$$"
  done
done

for v in old new; do
  dir=$old_dir; [[ $v == new ]] && dir=$new_dir
  for n in 2000 7000; do
    valgrind --tool=callgrind --callgrind-out-file="$work/cg.$v.$n" "$dir/flight_steps" "$n" \
      > /dev/null 2>&1
  done
done

/usr/bin/python3 - "$work" "$work/cpu.txt.$$" <<'PY'
import collections, re, subprocess, sys
work, cpu_file = sys.argv[1], sys.argv[2]
cpu = collections.defaultdict(list)
for line in open(cpu_file):
    v, ns = line.split()
    cpu[v].append(float(ns))
TASKS = ["imu", "rate", "motors", "rx", "attitude", "position", "telemetry", "cli", "network"]
def inclusive(path):
    # Inclusive instructions per function symbol (the largest entry: inlined code is listed
    # under each source file it came from).
    out = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--auto=no", "--threshold=100",
                          path], capture_output=True, text=True, check=True).stdout
    d = {}
    total = 0
    for line in out.splitlines():
        m = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+([^=].*)$", line)
        if not m:
            continue
        v = int(m.group(1).replace(",", ""))
        if "PROGRAM TOTALS" in line:
            total = v
            continue
        name = re.sub(r"\(.*$", "", m.group(2).split(":", 1)[-1])
        d[name] = max(d.get(name, 0), v)
    d["total"] = total
    return d
per = {}
for v in ("old", "new"):
    a, b = inclusive(f"{work}/cg.{v}.7000"), inclusive(f"{work}/cg.{v}.2000")
    per[v] = {k: (a.get(k, 0) - b.get(k, 0)) / 5000 for k in a}
print("instructions per step (callgrind, (7000 steps - 2000 steps) / 5000):")
print(f"  {'':24s} {'old':>7s} {'new':>7s} {'new-old':>8s}")
for t in TASKS:
    k = f"canopy::flight::Tasks::{t}"
    o, n = per["old"].get(k, 0), per["new"].get(k, 0)
    print(f"  task {t:19s} {o:7.0f} {n:7.0f} {n - o:+8.0f}")
for label, k in (("scheduler + tasks", "canopy::scheduler::Scheduler::run_until"),
                 ("plant (QuadModel)", "canopy::boards::host::QuadModel::step"),
                 ("whole step", "total")):
    o, n = per["old"].get(k, 0), per["new"].get(k, 0)
    print(f"  {label:24s} {o:7.0f} {n:7.0f} {n - o:+8.0f}")
o, n = per["old"]["total"], per["new"]["total"]
co, cn = min(cpu["old"]), min(cpu["new"])
print(f"flight step new/old: instructions {n / o:.3f} ({n:.0f} / {o:.0f}); "
      f"CPU time {cn / co:.3f} (best of {len(cpu['old'])}: {cn:.0f} / {co:.0f} ns)")
PY
rm -f "$work/cpu.txt.$$"
