#!/usr/bin/env bash
# The GPU benchmark of issue 3, for a machine with a real GPU (the device tool's H100/H200).
# Build first (here, x86-64): cargo build --release; then carry target/release/fissure.
# Prints `fissure bench --backend gpu --json` for cubes of 10^3 .. 50^3 nodes and a 100k+ node
# mesh (47^3 = 103,823 nodes), and the 4,725-node dynamic step at tolerance 1e-4, with the CPU
# baseline of the same machine in the same run; then the blunt dissection (300 steps), the brain
# retraction and the hemisphere press (250 each) on the GPU with block Jacobi and with
# multigrid, and the CPU at tol 1e-9 as their reference (bench/force_error.py prints ms,
# iterations and the force error of each).
set -u
bin=${FISSURE_BIN:-target/release/fissure}
out=${OUT:-.}
"$bin" bench --backend gpu --n 10,15,20,25,30,40,47,50 --steps 20 --json >"$out/gpu_cubes.json" 2>"$out/gpu_cubes.err"
"$bin" bench --backend gpu --nodes 15,15,21 --tol 1e-4 --steps 100 --json >"$out/gpu_4725.json" 2>"$out/gpu_4725.err"
"$bin" bench --backend cpu --threads 0 --paths projected --n 25 --steps 20 --json >"$out/cpu_25.json" 2>"$out/cpu_25.err"
"$bin" bench --backend cpu --threads 0 --paths projected --nodes 15,15,21 --tol 1e-4 --steps 100 --json >"$out/cpu_4725.json" 2>"$out/cpu_4725.err"
"$bin" accuracy --steps 20 --paths projected --preconditioners block-jacobi --tols 1e-4,1e-6 --gpu --gpu-tols 1e-4,1e-6,1e-7 >"$out/accuracy.txt" 2>&1
for f in "$out"/*.json; do echo "== $f"; grep -E '"(num_nodes|total_ms|element_plus_assembly_ms|solve_ms|iterations|backend)"' "$f"; done
tail -12 "$out/accuracy.txt"
# The contact scenes, each on the GPU with block Jacobi and with multigrid, and the CPU at tol
# 1e-9 as their reference: iterations, ms per step and the force error of each.
for scene in blunt-dissection:300 brain-retraction:250 hemisphere-press:250; do
  name=${scene%%:*}
  steps=${scene##*:}
  for pc in block-jacobi amg; do
    echo "== $name, GPU, $pc"
    "$bin" run "scenarios/$name.toml" --backend gpu --preconditioner $pc --steps "$steps" --out "$out/${name}_gpu_$pc" --force 2>&1 | grep -E '^(summary|phases|host)'
  done
  "$bin" run "scenarios/$name.toml" --backend cpu --tol 1e-9 --steps "$steps" --out "$out/${name}_ref" --force >/dev/null 2>&1
  python3 bench/force_error.py "$out/${name}_ref" "$out/${name}_gpu_block-jacobi" "$out/${name}_gpu_amg"
done
