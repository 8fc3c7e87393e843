#!/bin/bash
# Campaign throughput of canopy-evaluate (docs/performance.md, "Evaluation campaigns"): simulated
# flight-seconds per wall-second for a few short camera + network flights, --jobs 1 and --jobs 2
# alternately in one run (and, with --slurm, the same flights as array jobs on the cluster in
# $SLURM_CONF at --array-limit 1 and 2). Prints one Markdown row per run, with the load average.
#
#   bench/evaluate/campaign.sh BUILD_DIR [--seconds S] [--rounds N] [--slurm]
#
# Flights: mtrl and forward, forest, seeds 1 and 2 (4 flights of S autonomous seconds, default
# 60, plus the take-off). Simulated seconds are canopy-sim's sim_time_s (take-off included);
# "flight RTF" is the mean of the flights' own real_time_factor.
set -eu
build=${1:?usage: campaign.sh BUILD_DIR [--seconds S] [--rounds N] [--slurm]}
shift
seconds=60
rounds=2
slurm=0
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --rounds) rounds=$2; shift 2 ;;
    --slurm) slurm=1; shift ;;
    *) echo "campaign.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
eval_bin=$build/bin/canopy-evaluate
[ -x "$eval_bin" ] || { echo "campaign.sh: $eval_bin is not built (cmake --build $build --target canopy-evaluate canopy-sim canopy-fw)" >&2; exit 2; }
if [ $slurm -eq 1 ] && ! sinfo -h >/dev/null 2>&1; then
  echo "campaign.sh: --slurm: no reachable cluster (scripts/slurm-local up, then its export SLURM_CONF=...)" >&2
  exit 2
fi
tmp=$(mktemp -d "${TMPDIR:-/tmp}/canopy-campaign-bench.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
flights=(--methods mtrl,forward --envs forest --seeds 1,2 --seconds "$seconds" --no-plots)

summary() {   # summary OUT WALL_S LABEL
  /usr/bin/python3 - "$1" "$2" "$3" "$(cut -d' ' -f1 /proc/loadavg)" <<'PY'
import glob, json, os, sys
out, wall, label, load = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
sims = [json.load(open(p)) for p in sorted(glob.glob(os.path.join(out, "flights", "*", "sim.json")))]
sim_s = sum(s["sim_time_s"] for s in sims)
fw = [json.load(open(p))["wall_s"] for p in glob.glob(os.path.join(out, "flights", "*", "flight.json"))]
rtf = sum(s["real_time_factor"] for s in sims) / max(len(sims), 1)
print("| %s | %d | %.1f | %.1f | %.1f | **%.1f** | %.1f | %s |" % (
    label, len(sims), sim_s, sum(fw), wall, sim_s / wall, rtf, load))
PY
}

run() {   # run LABEL ARGS...
  local label=$1 out t0 t1
  shift
  out=$tmp/$(echo "$label" | tr -c 'a-z0-9\n' '_')
  rm -rf "$out"
  t0=$(date +%s.%N)
  "$eval_bin" "${flights[@]}" "$@" --out "$out" 2> "$out.log" || { cat "$out.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  summary "$out" "$(awk -v a="$t0" -v b="$t1" 'BEGIN { print b - a }')" "$label"
}

echo "| run | flights | simulated s | flights' wall s (sum) | campaign wall s | **sim s / wall s** | flight RTF (mean) | load |"
echo "|---|---:|---:|---:|---:|---:|---:|---:|"
for ((r = 1; r <= rounds; ++r)); do
  run "local --jobs 1 ($r)" --jobs 1
  run "local --jobs 2 ($r)" --jobs 2
  if [ $slurm -eq 1 ]; then
    run "slurm --array-limit 1 ($r)" --backend slurm --array-limit 1 --wait
    run "slurm --array-limit 2 ($r)" --backend slurm --array-limit 2 --wait
  fi
done
