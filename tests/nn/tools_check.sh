#!/usr/bin/env bash
# Tool-level checks: mtrl-random-model -> mtrl-infer (all engines, --json, --dump) -> the
# independent numpy re-implementation (check_dump.py); bad PPM / model inputs give named errors;
# the Python writer sketch of docs/nn-format.md writes a model the loader accepts.
# Usage: tools_check.sh TOOL_DIR WORK_DIR   (exit 77 = skipped: no numpy)
set -euo pipefail
tools=$1
work=$2
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work" && mkdir -p "$work"
fail() { echo "FAIL: $*" >&2; exit 1; }
expect_error() {  # expect_error "regex" cmd...
  local want=$1; shift
  if out=$("$@" 2>&1); then fail "succeeded: $* ($out)"; fi
  echo "$out" | grep -Eq "$want" || fail "message '$out' lacks /$want/"
  echo "ok: error '$out'"
}
/usr/bin/python3 - "$work" <<'PY'
import random, sys
w = sys.argv[1]
data = bytes(random.Random(5).randrange(256) for _ in range(64 * 64 * 3))
open(w + "/frame.ppm", "wb").write(b"P6\n# a comment\n64 64\n255\n" + data)
open(w + "/deep.ppm", "wb").write(b"P6\n64 64\n65535\n" + data)
open(w + "/small.ppm", "wb").write(b"P6\n32 32\n255\n" + data[:32 * 32 * 3])
open(w + "/ascii.ppm", "wb").write(b"P3\n64 64\n255\n0 0 0\n")
open(w + "/short.ppm", "wb").write(b"P6\n64 64\n255\n" + data[:1000])
PY
"$tools/mtrl-random-model" --preset f405 --kind int8 --seed 9 --out "$work/m8.mtrl" >/dev/null
"$tools/mtrl-random-model" --preset f405 --kind float --seed 9 --out "$work/mf.mtrl" >/dev/null
opt=$("$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work/frame.ppm" --json)
ref=$("$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work/frame.ppm" --json --engine reference)
[ "${opt#*outputs}" = "${ref#*outputs}" ] || fail "optimised and reference outputs differ: $opt / $ref"
echo "ok: optimised == reference outputs"
"$tools/mtrl-infer" --model "$work/mf.mtrl" --image "$work/frame.ppm" | grep -q '^qz ' || fail "float run"
expect_error "maxval 65535" "$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work/deep.ppm"
expect_error "32x32, the model needs 64x64" "$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work/small.ppm"
expect_error "magic 'P3'" "$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work/ascii.ppm"
expect_error "truncated PPM pixel data" "$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work/short.ppm"
expect_error "bad magic" "$tools/mtrl-infer" --model "$work/frame.ppm" --image "$work/frame.ppm"
# A directory opens like a file (fopen succeeds): named, not an abort on its size.
expect_error "cannot read '$work': it is a directory" "$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work"
expect_error "cannot read '$work': it is a directory" "$tools/mtrl-infer" --model "$work" --image "$work/frame.ppm"
head -c 5000 "$work/m8.mtrl" > "$work/cut.mtrl"
expect_error "truncated: header says" "$tools/mtrl-infer" --model "$work/cut.mtrl" --image "$work/frame.ppm"
expect_error "unknown argument" "$tools/mtrl-infer" --model "$work/m8.mtrl" --bogus
# The Python writer sketch in docs/nn-format.md produces a file the C++ loader accepts.
/usr/bin/python3 "$here/spec_writer.py" "$here/../.." f405 "$work/spec.mtrl" >/dev/null
"$tools/mtrl-infer" --model "$work/spec.mtrl" --image "$work/frame.ppm" --json | grep -q '"kind": "float32"' \
  || fail "model written from the docs/nn-format.md sketch was not accepted"
echo "ok: docs/nn-format.md Python sketch writes a valid model"
"$tools/mtrl-infer" --model "$work/m8.mtrl" --image "$work/frame.ppm" --dump "$work/dump" >/dev/null
[ -f "$work/dump/manifest.json" ] || fail "no manifest"
if ! /usr/bin/python3 -c "import numpy" 2>/dev/null; then echo "numpy missing: skipping dump check"; exit 77; fi
/usr/bin/python3 "$here/check_dump.py" "$work/dump"
