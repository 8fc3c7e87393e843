#!/usr/bin/env bash
# Puts this tree's plant (boards/host: QuadModel and its sensor views, with their noise) into
# an exported old tree, so that both cores fly the same plant and read the same sensors: the
# plant is the bench's, not the core's. A file is copied only when it differs (the old build
# then recompiles what uses it).
#   bench/flight/same_plant.sh THIS_TREE OLD_TREE
set -euo pipefail
[[ $# -eq 2 && -d $1/boards/host && -d $2/boards/host ]] || {
  echo "usage: bench/flight/same_plant.sh THIS_TREE OLD_TREE (both with boards/host)" >&2; exit 2; }
cp -r "$1/bench/flight" "$2/bench/"
for f in boards/host/host.hpp boards/host/quad_model.cpp; do
  cmp -s "$1/$f" "$2/$f" || cp "$1/$f" "$2/$f"
done
