#!/bin/bash
# ctest sitl_evaluate_slurm (label slurm): a real single-node Slurm cluster (scripts/slurm-local
# in a temp folder, stopped on every exit path) flies a small campaign through sbatch (2 methods
# x 2 worlds x 2 seeds x 20 s); the merged table must be byte-identical to the local backend's
# on the same flights. Then: a merge over a truncated and a missing flight result names both and
# merges nothing; submitting again flies only those two; an unknown partition is refused.
#   slurm_test.sh CANOPY_EVALUATE SLURM_LOCAL
# Exit 77 (ctest: skipped) with the reason when Slurm, munge or root is missing.
set -u
readonly SKIP=77
eval_bin=$1
slurm_local=$2
skip() { echo "SKIP: $*"; exit $SKIP; }
fail() { echo "FAIL: $*"; exit 1; }

missing=()
for t in munged slurmctld slurmd sbatch sinfo squeue scontrol scancel; do
  command -v "$t" >/dev/null 2>&1 || missing+=("$t")
done
[ ${#missing[@]} -eq 0 ] || skip "not installed: ${missing[*]} (Debian slurm-wlm and munge: scripts/deps.sh)"
[ "$(id -u)" -eq 0 ] || skip "the single-node cluster runs as root (SlurmUser=root); run as root"
[ -r /etc/munge/munge.key ] || skip "no munge key at /etc/munge/munge.key (reinstall munge)"

tmp=$(mktemp -d "${TMPDIR:-/tmp}/canopy-slurm-test.XXXXXX") || fail "mktemp"
cleanup() {
  "$slurm_local" down --state "$tmp/cluster" >/dev/null 2>&1
  rm -rf "$tmp"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

out=$("$slurm_local" up --state "$tmp/cluster") || fail "slurm-local up: $out"
eval "$out"
[ "$SLURM_CONF" = "$tmp/cluster/slurm.conf" ] || fail "slurm-local up printed no export SLURM_CONF: $out"

args=(--methods mtrl,forward --envs forest,plain --seeds 1,2 --seconds 20 --no-plots)
show_logs() { tail -n 5 "$tmp"/slurm/slurm/logs/* "$tmp/cluster/slurmctld.log" 2>/dev/null; }

"$eval_bin" --backend slurm "${args[@]}" --out "$tmp/slurm" --wait 2> "$tmp/submit.log" \
  || { cat "$tmp/submit.log"; show_logs; fail "the campaign through sbatch failed"; }
grep -q "submitted 8 of 8 flights as array job" "$tmp/submit.log" || fail "no array job: $(cat "$tmp/submit.log")"
[ -f "$tmp/slurm/slurm/logs/task-7.out" ] || fail "array task 7 wrote no log: the flights did not run as array tasks"
[ -z "$(squeue -h -o %i)" ] || fail "jobs left in the queue: $(squeue)"

"$eval_bin" "${args[@]}" --jobs 2 --out "$tmp/local" 2> "$tmp/local.log" || { cat "$tmp/local.log"; fail "the local backend failed"; }
cmp "$tmp/slurm/table.md" "$tmp/local/table.md" || { diff "$tmp/slurm/table.md" "$tmp/local/table.md"; fail "merged table.md differs from the local one"; }
grep -q "^Worlds: seeds 1, 2, the train split (0-499; sitl/splits/splits.json), not the test split" "$tmp/slurm/table.md" \
  || fail "table.md does not name the split of its worlds"
/usr/bin/python3 - "$tmp/slurm/table.json" "$tmp/local/table.json" <<'PY' || fail "table.json differs beyond wall_s"
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
for t in (a, b):
    t.pop("wall_s")
    for f in t["flights"]:
        f.pop("wall_s")
sys.exit(0 if a == b and a["split"] == "train" else 1)
PY

# A truncated result and a missing one: the merge names both, with their task logs, and merges nothing.
cp "$tmp/slurm/table.md" "$tmp/table.before"
head -c 40 "$tmp/slurm/flights/mtrl-forest-s2/flight.json" > "$tmp/cut" && cp "$tmp/cut" "$tmp/slurm/flights/mtrl-forest-s2/flight.json"
rm "$tmp/slurm/flights/forward-plain-s1/flight.json"
"$eval_bin" --merge "$tmp/slurm" 2> "$tmp/merge.log"
rc=$?
[ $rc -eq 1 ] || fail "a merge with missing results exited $rc: $(cat "$tmp/merge.log")"
grep -q "flights/mtrl-forest-s2 (array task 1): flight.json is truncated or not JSON; log $tmp/slurm/slurm/logs/task-1.out" "$tmp/merge.log" \
  || fail "the truncated result is not named: $(cat "$tmp/merge.log")"
grep -q "flights/forward-plain-s1 (array task 6): no flight.json" "$tmp/merge.log" || fail "the missing result is not named: $(cat "$tmp/merge.log")"
grep -q "nothing merged" "$tmp/merge.log" || fail "no 'nothing merged': $(cat "$tmp/merge.log")"

# Submitting again flies only those two, and the table comes back the same.
"$eval_bin" --backend slurm "${args[@]}" --out "$tmp/slurm" --wait 2> "$tmp/resubmit.log" \
  || { cat "$tmp/resubmit.log"; show_logs; fail "the re-submission failed"; }
grep -q "submitted 2 of 8 flights as array job [0-9]* (tasks 1,6)" "$tmp/resubmit.log" || fail "re-submission: $(cat "$tmp/resubmit.log")"
cmp "$tmp/slurm/table.md" "$tmp/table.before" || fail "the re-flown flights changed the table"

# Bad input: an unknown partition, other settings in the same folder.
"$eval_bin" --backend slurm "${args[@]}" --partition nosuch --out "$tmp/slurm" 2> "$tmp/bad.log"
rc=$?
[ $rc -eq 2 ] && grep -q -- "--partition nosuch: the cluster has no such partition (sinfo lists: local (default))" "$tmp/bad.log" \
  || fail "unknown partition: exit $rc: $(cat "$tmp/bad.log")"
"$eval_bin" --backend slurm --methods mtrl,forward --envs forest,plain --seeds 1,2 --seconds 30 --no-plots --out "$tmp/slurm" 2> "$tmp/bad.log"
rc=$?
[ $rc -eq 2 ] && grep -q "holds a campaign with other settings (they differ in: flight_s)" "$tmp/bad.log" \
  || fail "other settings: exit $rc: $(cat "$tmp/bad.log")"
echo "PASS: slurm campaign == local campaign (8 flights), resubmission flew 2, bad input refused"
