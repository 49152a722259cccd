#!/usr/bin/env bash
# Iterations, ms per step and error of each preconditioner setting on the built-in scenes, in one
# run: a tolerance-1e-9 block-Jacobi reference per scene, then every setting, each compared with
# the reference by bench/force_error.py (largest instrument-force error over the run / peak
# force, steps whose removed elements differ).
#
#   bench/solver_table.sh [FISSURE_BINARY] [OUT_DIR]
#
# Default binary: target/release/fissure. Runs blunt-dissection for 300 steps and
# brain-retraction for 250 (the solver issue's definitions). Times are this machine's, one run
# each: compare settings within one table, not across machines.
set -euo pipefail
BIN=${1:-target/release/fissure}
OUT=${2:-out/solver-table}
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT"
AMG="--preconditioner amg"
configs=(
  "bj-1e-3|--tol 1e-3"
  "bj-1e-6|--tol 1e-6"
  "amg-std-f64-refresh1-1e-3|--tol 1e-3 $AMG --amg-refresh-every 1"
  "amg-std-f64-1e-3|--tol 1e-3 $AMG --amg-refresh-every 0"
  "amg-std-f32-1e-3|--tol 1e-3 $AMG --amg-refresh-every 0 --amg-single-precision true"
  "amg-aggr-f64-1e-3|--tol 1e-3 $AMG --amg-refresh-every 0 --amg-aggressive true"
  "amg-aggr-f32-1e-3|--tol 1e-3 $AMG --amg-refresh-every 0 --amg-aggressive true --amg-single-precision true"
  "amg-aggr-f32-3e-3|--tol 3e-3 $AMG --amg-refresh-every 0 --amg-aggressive true --amg-single-precision true"
  "amg-std-f64-1e-6|--tol 1e-6 $AMG --amg-refresh-every 0"
  "amg-aggr-f32-1e-6|--tol 1e-6 $AMG --amg-refresh-every 0 --amg-aggressive true --amg-single-precision true"
)
for scene in blunt-dissection:300 brain-retraction:250; do
  name=${scene%%:*}; steps=${scene##*:}
  echo "== $name ($steps steps)"
  "$BIN" run "$name" --steps "$steps" --tol 1e-9 --out "$OUT/$name/ref" > /dev/null
  dirs=()
  for c in "${configs[@]}"; do
    label=${c%%|*}; opts=${c#*|}
    # shellcheck disable=SC2086
    "$BIN" run "$name" --steps "$steps" $opts --out "$OUT/$name/$label" > /dev/null
    dirs+=("$OUT/$name/$label")
  done
  python3 "$HERE/force_error.py" "$OUT/$name/ref" "${dirs[@]}"
done
