#!/bin/bash
# Where a camera + network flight's CPU time goes (docs/performance.md, "Evaluation campaigns"):
# perf's cpu-clock sampler (the software clock: these VMs have no hardware counters) over one
# canopy-evaluate flight, each sample put in the first category its symbol or call chain names.
#
#   bench/evaluate/profile.sh BUILD_DIR [--seconds S] [--env E] [--method M]
#
# Needs perf (Debian linux-perf). Prints the shares per process and the flight's wall times.
set -eu
build=${1:?usage: profile.sh BUILD_DIR [--seconds S] [--env E] [--method M]}
shift
seconds=60
env=forest
method=mtrl
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --env) env=$2; shift 2 ;;
    --method) method=$2; shift 2 ;;
    *) echo "profile.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
command -v perf >/dev/null || { echo "profile.sh: perf is not installed (Debian linux-perf)" >&2; exit 2; }
[ -x "$build/bin/canopy-evaluate" ] || { echo "profile.sh: $build/bin/canopy-evaluate is not built" >&2; exit 2; }
tmp=$(mktemp -d "${TMPDIR:-/tmp}/canopy-profile.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
t0=$(date +%s.%N)
perf record -q -e cpu-clock -F 2000 -g -o "$tmp/perf.data" -- "$build/bin/canopy-evaluate" --methods "$method" --envs "$env" \
  --seeds 1 --seconds "$seconds" --no-plots --out "$tmp/out" 2> "$tmp/eval.log" || { cat "$tmp/eval.log" >&2; exit 1; }
t1=$(date +%s.%N)
perf script -i "$tmp/perf.data" 2>/dev/null > "$tmp/samples.txt"
/usr/bin/python3 - "$tmp/samples.txt" "$tmp/out" "$(awk -v a="$t0" -v b="$t1" 'BEGIN { print b - a }')" "$(cut -d' ' -f1 /proc/loadavg)" <<'PY'
import collections, glob, json, os, re, sys
samples, out, wall, load = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]
# First match wins, tried on every frame from the leaf up.
CATEGORIES = [
    ("bus wait (spin, sched_yield, futex)", r"LocalBus::wait_readable|sched_yield|futex|finish_task_switch|__schedule"),
    ("bus hand-over (send, receive)", r"LocalBus::(send|receive)|socketcan::"),
    ("camera render (shading, ray casts, plan)", r"camera::|AsyncRenderer|env::intersect|raycast_ground|height_at|cell_hit|fbm2|strips|introsort"),
    ("network (int8 inference)", r"canopy::nn::"),
    ("deadline clock (clock_gettime)", r"clock_gettime|thread_cpu_clock|DeadlineClock|posix_cpu"),
    ("physics + sensor models", r"airframe|SimTK|Simbody|sensors::|normal_distribution|generate_canonical|mersenne"),
    ("DroneCAN codec", r"dronecan::"),
    ("firmware control + estimation", r"canopy::(flight|control|estimation|firmware|fw)|boards::"),
    ("process start, harness, JSON/CSV", r"_dl_|dl_main|ld-linux|nlohmann|Environment::finish|value_noise|execve|exit_mmap|do_exit"),
    ("libm (textures, physics)", r"libm\.so"),
]
shares = collections.defaultdict(collections.Counter)
total = collections.Counter()
comm = None
frames = []

def flush():
    if comm is None:
        return
    who = comm if comm in ("canopy-sim", "canopy-fw") else "other"
    cat = "other"
    for name, pat in CATEGORIES:
        if any(re.search(pat, f) for f in frames):
            cat = name
            break
    shares[cat][who] += 1
    total[who] += 1

for line in open(samples, errors="replace"):
    if not line.strip():
        flush()
        comm, frames = None, []
    elif not line.startswith((" ", "\t")):
        comm = line.split()[0]
    else:
        frames.append(line.strip())
flush()
n = sum(total.values())
print("| category | canopy-sim | canopy-fw | other | all |")
print("|---|---:|---:|---:|---:|")
for name, _ in CATEGORIES + [("other", "")]:
    c = shares.get(name, collections.Counter())
    if sum(c.values()) == 0:
        continue
    print("| %s | %.1f %% | %.1f %% | %.1f %% | **%.1f %%** |" % (
        name, *(100.0 * c[w] / n for w in ("canopy-sim", "canopy-fw", "other")), 100.0 * sum(c.values()) / n))
print("| all | %.1f %% | %.1f %% | %.1f %% | 100 %% (%d samples at 2 kHz = %.2f s CPU) |" % (
    *(100.0 * total[w] / n for w in ("canopy-sim", "canopy-fw", "other")), n, n / 2000.0))
sim = json.load(open(glob.glob(os.path.join(out, "flights", "*", "sim.json"))[0]))
fl = json.load(open(glob.glob(os.path.join(out, "flights", "*", "flight.json"))[0]))
print()
print("simulated %.1f s; canopy-sim's own wall %.2f s (RTF %.1f); the flight as canopy-evaluate saw it %.2f s; "
      "canopy-evaluate in all %.2f s (setup, maps, table); %d frames, %d network outputs; load %s" % (
          sim["sim_time_s"], sim["wall_time_s"], sim["real_time_factor"], fl["wall_s"], wall, sim["camera"]["frames"],
          fl["network_outputs"], load))
PY
