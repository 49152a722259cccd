#!/usr/bin/env bash
# Iterations, ms per step and error of each preconditioner setting on the contact scenes, in one
# run: a tolerance-1e-9 reference per scene (the scene's own preconditioner), then every
# setting, each compared with the reference by bench/force_error.py (largest instrument-force
# error over the run / peak force, steps whose removed elements differ; ms per scene step).
#
#   bench/solver_table.sh [FISSURE_BINARY] [OUT_DIR]
#
# Default binary: target/release/fissure. Runs the blunt dissection for 300 steps, the brain
# retraction and the hemisphere press for 250 (the solver issue's definitions), the Sylvian
# retraction on the hemisphere for 300, on the CPU.
# Times are this machine's, one run each: compare settings within one table, not across
# machines.
set -euo pipefail
BIN=${1:-target/release/fissure}
OUT=${2:-out/solver-table}
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/.." && pwd)
mkdir -p "$OUT"
AMG="--preconditioner amg"
configs=(
  "bj-1e-6|--preconditioner block-jacobi --tol 1e-6"
  "bj-1e-8|--preconditioner block-jacobi --tol 1e-8"
  "amg-1e-6|$AMG --tol 1e-6"
  "amg-2e-7|$AMG --tol 2e-7"
  "amg-1e-7|$AMG --tol 1e-7"
)
for scene in blunt-dissection:300 brain-retraction:250 hemisphere-press:250 hemisphere-sylvian:300; do
  name=${scene%%:*}; steps=${scene##*:}
  src="$ROOT/scenarios/$name.toml"
  echo "== $name ($steps steps)"
  "$BIN" run "$src" --backend cpu --steps "$steps" --tol 1e-9 --out "$OUT/$name/ref" --force > /dev/null 2>&1
  dirs=()
  for c in "${configs[@]}"; do
    label=${c%%|*}; opts=${c#*|}
    # shellcheck disable=SC2086
    "$BIN" run "$src" --backend cpu --steps "$steps" $opts --out "$OUT/$name/$label" --force > /dev/null 2>&1
    dirs+=("$OUT/$name/$label")
  done
  python3 "$HERE/force_error.py" "$OUT/$name/ref" "${dirs[@]}"
done
