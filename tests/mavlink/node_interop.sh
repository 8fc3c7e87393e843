#!/bin/sh
# Runs a node-mavlink check (SCRIPT.js in this folder, with ARGS) with node-mavlink 2.3.x installed
# by npm into NPM_DIR (the test's build directory). Exit 77 (ctest: skipped) names what is missing.
#   node_interop.sh SCRIPT NPM_DIR ARGS...
set -u
script=$1
dir=$2
shift 2
here=$(cd "$(dirname "$0")" && pwd)
if ! command -v node >/dev/null 2>&1; then
  echo "skipped: node is missing (Debian package nodejs)"
  exit 77
fi
if [ ! -f "$dir/installed" ]; then
  if ! command -v npm >/dev/null 2>&1; then
    echo "skipped: npm is missing (Debian package npm), needed to install node-mavlink 2.3.x"
    exit 77
  fi
  mkdir -p "$dir"
  exec 9>"$dir.lock"   # tests sharing NPM_DIR install once: the others wait here
  flock 9
  if [ ! -f "$dir/installed" ]; then
    if ! npm install --prefix "$dir" --no-audit --no-fund --loglevel=error \
         node-mavlink@~2.3.0 >"$dir/npm-install.log" 2>&1; then
      echo "skipped: npm could not install node-mavlink@~2.3.0 into $dir (log: $dir/npm-install.log):"
      tail -n 5 "$dir/npm-install.log"
      exit 77
    fi
    touch "$dir/installed"
  fi
  exec 9>&-
fi
NODE_PATH="$dir/node_modules" exec node "$here/$script" "$@"
