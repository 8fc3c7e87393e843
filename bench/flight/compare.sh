#!/usr/bin/env bash
# The 1 ms FlightCore step of this tree against the core before issue 21 (tasks sharing one
# struct, commit 0773a23), measured in one run: CPU time (Google Benchmark, the two binaries
# alternately, RUNS times each) and instructions (callgrind, difference of 7000 and 2000 steps),
# total and per task. The old core is exported from git into WORK_DIR/old with this
# bench/flight and this tree's plant copied in (bench/flight/same_plant.sh) and built there
# (sitl flags, only the two bench targets).
# With --publish FILE it also writes the results as markdown to FILE (docs/results/flight_step.md
# is that file: the docs link to it and copy no number from it).
# Needs git, valgrind, python3 and a configured build/sitl.
#   bench/flight/compare.sh WORK_DIR [RUNS] [--publish FILE]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
usage="usage: bench/flight/compare.sh WORK_DIR [RUNS] [--publish FILE]"
publish=""
args=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --publish)
      [[ $# -ge 2 && -n $2 ]] || { echo "compare.sh: --publish needs a file name" >&2; exit 2; }
      publish=$2
      shift 2 ;;
    -*) echo "compare.sh: unknown option '$1'" >&2; echo "$usage" >&2; exit 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
[[ ${#args[@]} -ge 1 && ${#args[@]} -le 2 ]] || { echo "$usage" >&2; exit 2; }
set -- "${args[@]}"
runs=${2:-3}
[[ $runs =~ ^[1-9][0-9]*$ ]] || { echo "compare.sh: RUNS '$runs' is not a positive count" >&2; exit 2; }
if [[ -n $publish ]]; then
  publish_dir=$(dirname "$publish")
  [[ -d $publish_dir && -w $publish_dir ]] || {
    echo "compare.sh: cannot write '$publish' (no writable folder '$publish_dir')" >&2; exit 2; }
fi
for tool in git valgrind callgrind_annotate; do
  command -v "$tool" > /dev/null || { echo "compare.sh: $tool not found" >&2; exit 2; }
done
old_commit=0773a23
mkdir -p "$1"
work=$(cd "$1" && pwd)

# This tree.
cmake --build "$root/build/sitl" -j2 --target flight_step_bench flight_steps > "$work/new_build.log"
new_dir="$root/build/sitl/bench/flight"
# The old core, on this tree's plant (bench/flight/same_plant.sh).
if [[ ! -f "$work/old/build/build.ninja" ]]; then
  rm -rf "$work/old" && mkdir -p "$work/old/src"
  git -C "$root" archive "$old_commit" | tar -x -C "$work/old/src"
  "$root/bench/flight/same_plant.sh" "$root" "$work/old/src"
  cmake -S "$work/old/src" -B "$work/old/build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCANOPY_BOARD=sitl > "$work/old_build.log"
fi
"$root/bench/flight/same_plant.sh" "$root" "$work/old/src"
cmake --build "$work/old/build" -j2 --target flight_step_bench flight_steps >> "$work/old_build.log"
old_dir="$work/old/build/bench/flight"

load_before=$(cut -d' ' -f1-3 /proc/loadavg)
echo "CPU time per step (ns, Google Benchmark), load $load_before:"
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

load_after=$(cut -d' ' -f1-3 /proc/loadavg)
commit=$(git -C "$root" rev-parse --short HEAD)
dirty=$(git -C "$root" status --porcelain --untracked-files=no | head -1)
[[ -n $dirty ]] && commit="$commit + uncommitted changes"
/usr/bin/python3 - "$work" "$work/cpu.txt.$$" "$publish" "$runs" "$old_commit" "$commit" \
    "$load_before" "$load_after" "$(nproc)" "$(uname -m)" <<'PY'
import collections, re, subprocess, sys
work, cpu_file, publish, runs, old_commit, commit, load_before, load_after, cores, arch = sys.argv[1:11]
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
def self_by_file(path):
    # Exclusive instructions per source file (inlined code counts where its source lives).
    out = subprocess.run(["callgrind_annotate", "--inclusive=no", "--auto=no", "--threshold=100",
                          path], capture_output=True, text=True, check=True).stdout
    d = collections.Counter()
    for line in out.splitlines():
        m = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+([^=].*)$", line)
        if not m or "PROGRAM TOTALS" in line:
            continue
        f = m.group(2).split(":", 1)[0]
        f = re.sub(r"^.*/\.\./", "", f)        # ccache's relative build paths
        f = re.sub(r"^.*/old/src/", "", f)                       # the old tree's copy
        f = re.sub(r"^src/(?=(firmware|boards|tests|bench)/)", "", f)
        f = re.sub(r"^/usr/include/c\+\+/\d+/", "libstdc++: ", f)
        f = re.sub(r"^/usr/include/eigen3/", "eigen: ", f)
        d[f] += int(m.group(1).replace(",", ""))
    return d
per, files = {}, {}
for v in ("old", "new"):
    a, b = inclusive(f"{work}/cg.{v}.7000"), inclusive(f"{work}/cg.{v}.2000")
    per[v] = {k: (a.get(k, 0) - b.get(k, 0)) / 5000 for k in a}
    fa, fb = self_by_file(f"{work}/cg.{v}.7000"), self_by_file(f"{work}/cg.{v}.2000")
    files[v] = {k: (fa.get(k, 0) - fb.get(k, 0)) / 5000 for k in fa}
rows = []
for t in TASKS:
    k = f"canopy::flight::Tasks::{t}"
    rows.append((f"task {t}", per["old"].get(k, 0), per["new"].get(k, 0)))
for label, k in (("scheduler + tasks", "canopy::scheduler::Scheduler::run_until"),
                 ("plant (QuadModel)", "canopy::boards::host::QuadModel::step"),
                 ("whole step", "total")):
    rows.append((label, per["old"].get(k, 0), per["new"].get(k, 0)))
print("instructions per step (callgrind, (7000 steps - 2000 steps) / 5000):")
print(f"  {'':24s} {'old':>7s} {'new':>7s} {'new-old':>8s}")
for label, o, n in rows:
    print(f"  {label:24s} {o:7.0f} {n:7.0f} {n - o:+8.0f}")
moved = sorted(((files["new"].get(k, 0) - files["old"].get(k, 0), k)
                for k in set(files["old"]) | set(files["new"])), key=lambda r: -abs(r[0]))
moved = [(d, k) for d, k in moved if abs(d) >= 5][:16]
print("self instructions per step by source file, largest changes (new - old):")
for d, k in moved:
    print(f"  {k:60s} {files['old'].get(k, 0):7.0f} {files['new'].get(k, 0):7.0f} {d:+8.0f}")
o, n = per["old"]["total"], per["new"]["total"]
co, cn = min(cpu["old"]), min(cpu["new"])
summary = (f"flight step new/old: instructions {n / o:.3f} ({n:.0f} / {o:.0f}); "
           f"CPU time {cn / co:.3f} (best of {len(cpu['old'])}: {cn:.0f} / {co:.0f} ns)")
print(summary)
if publish:
    L = []
    L.append("# FlightCore step: the core before issue 21 vs this tree")
    L.append("")
    L.append("Generated by `bench/flight/compare.sh WORK_DIR " + runs + " --publish "
             "docs/results/flight_step.md`; do not edit (the method is in "
             "[../performance.md](../performance.md#flightcore-step-shared-struct-vs-stages-on-topics)).")
    L.append("")
    L.append(f"Old: commit {old_commit} (tasks sharing one struct). New: commit {commit}. "
             "Both on this tree's plant (bench/flight/same_plant.sh). "
             f"One run on {cores} cores ({arch}), load average {load_before} before and "
             f"{load_after} after (1, 5, 15 min); sitl flags (RelWithDebInfo, -O2).")
    L.append("")
    L.append("| one 1 ms step, one host core | old | new | new / old |")
    L.append("|---|---:|---:|---:|")
    L.append(f"| CPU time (Google Benchmark, best of {len(cpu['old'])} alternating runs) | "
             f"{co:.0f} ns | {cn:.0f} ns | **{cn / co:.3f}** |")
    L.append(f"| instructions (callgrind, (7000 - 2000 steps) / 5000) | {o:.0f} | {n:.0f} | "
             f"**{n / o:.3f}** |")
    L.append("")
    L.append("CPU time of each run (ns): old " + ", ".join(f"{x:.0f}" for x in cpu["old"]) +
             "; new " + ", ".join(f"{x:.0f}" for x in cpu["new"]) + ".")
    L.append("")
    L.append("Instructions per 1 ms step, inclusive per task (the tasks due in it, averaged):")
    L.append("")
    L.append("| | old | new | new - old |")
    L.append("|---|---:|---:|---:|")
    for label, o_, n_ in rows:
        L.append(f"| {label} | {o_:.0f} | {n_:.0f} | {n_ - o_:+.0f} |")
    L.append("")
    L.append("Self instructions per step by source file (inlined code counted where its source "
             "lives), the largest changes:")
    L.append("")
    L.append("| source file | old | new | new - old |")
    L.append("|---|---:|---:|---:|")
    for d, k in moved:
        L.append(f"| `{k}` | {files['old'].get(k, 0):.0f} | {files['new'].get(k, 0):.0f} | {d:+.0f} |")
    L.append("")
    with open(publish, "w") as f:
        f.write("\n".join(L))
    print(f"wrote {publish}")
PY
rm -f "$work/cpu.txt.$$"
