#!/usr/bin/env bash
# Checks that two builds of `fissure` give the same per-step results, to the last digit, on the
# CPU: runs each scene with both binaries and compares their steps.csv with the wall-clock
# columns (*_ms) removed. Used for refactors that must not change behaviour.
#
#   bench/same_steps.sh OLD_BIN NEW_BIN [STEPS]     (e.g. a build of the previous commit)
set -euo pipefail
old=$1
new=$2
steps=${3:-300}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
status=0
for scene in blunt-dissection brain-retraction; do
  for which in old new; do
    bin=$old
    [ "$which" = new ] && bin=$new
    "$bin" run "$scene" --steps "$steps" --backend cpu --out "$work/$which-$scene" >/dev/null
    # Keep every column whose name does not end in _ms (the phase times).
    awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) keep[i] = ($i !~ /_ms$/) }
             { line = ""; for (i = 1; i <= NF; i++) if (keep[i]) line = line (line == "" ? "" : ",") $i; print line }' \
      "$work/$which-$scene/steps.csv" >"$work/$which-$scene.csv"
  done
  if cmp -s "$work/old-$scene.csv" "$work/new-$scene.csv"; then
    echo "$scene: $steps steps, $(head -1 "$work/new-$scene.csv" | tr , '\n' | wc -l) columns: identical"
  else
    echo "$scene: DIFFERENT"
    diff "$work/old-$scene.csv" "$work/new-$scene.csv" | head -5
    status=1
  fi
done
exit $status
