#!/usr/bin/env bash
# Runs the figures a refactoring must not change, with one `obm` binary, into a directory:
#
#   tools/compare-outputs.sh BEFORE_OBM /tmp/before
#   tools/compare-outputs.sh AFTER_OBM /tmp/after
#   diff -r /tmp/before /tmp/after && echo identical
#
# Every evaluation writes JSON (its own command line included, so each runs from the same scratch
# path), kept with its keys sorted (needs `jq`); the demo's console output is kept with what differs between any two runs masked (the
# session's random id, the port, wall-clock times). Everything runs on one thread: rayon splits a
# parallel reduction by work stealing, so with two threads the order in which floating-point sums
# are merged depends on timing, and the last digit of a mean can differ between two runs of the same
# binary. Takes about ten minutes (the shape and grasp evaluations dominate); two comparisons can run
# side by side on two cores.
set -euo pipefail
export RAYON_NUM_THREADS=1
obm=$(realpath "$1")
out=$2
mkdir -p "$out"
scratch=/tmp/obm-compare-outputs-$(basename "$out")
rm -rf "$scratch" && mkdir -p "$scratch"
# Each run writes into its own scratch directory under the same relative names, so that the command
# lines recorded in the JSON agree; the weights are the checkout's.
export OBM_WEIGHTS_DIR=$(realpath "$(dirname "$0")/../models/weights")
out=$(realpath "$out")
cd "$scratch"

run() { # NAME ARGS...: one evaluation, its JSON kept as NAME.json
  local name=$1; shift
  "$obm" eval "$@" --json "$name.json" > "$name.out"
  # Keys sorted (the JSON is written from typed structs, in field order) and the checkout's weights
  # directory masked, so that two binaries or two checkouts compare by their figures alone.
  jq -S . "$name.json" | sed "s#$OBM_WEIGHTS_DIR#WEIGHTS#g" > "$out/$name.json"
}
run household --task household --config A --model all --episodes 200 --seed 3
run fetch --task fetch --config A --model all --episodes 200 --seed 3
run kitchen --task kitchen --model all --episodes 200 --seed 3
run known-answer --task known-answer --config A --model all --episodes 20 --seed 3
run clustering --task clustering --variant normal --model all --episodes 100 --seed 3
run tracking --task tracking --model all --episodes 100 --seed 3
run shape --task shape --config A --model obm --episodes 50 --seed 3
run grasp --task grasp --config A --model obm --episodes 50 --seed 3

"$obm" demo --out demo.rrd \
  | sed -E 's/[0-9a-f]{32}/SESSION/g; s/127\.0\.0\.1:[0-9]+/127.0.0.1:PORT/g; s/in [0-9.]+ s: median [0-9.]+ ms, max [0-9.]+ ms/in T s: median T ms, max T ms/' \
  > "$out/demo.txt"
echo "wrote $out"
