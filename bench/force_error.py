#!/usr/bin/env python3
"""Error of runs against a reference run, from their steps.csv files (`fissure run --out DIR`).

    bench/force_error.py REF_DIR RUN_DIR [RUN_DIR ...]

For each run: the median and max ms per scene step (`scene_total_ms`: the implicit step and the
contact and fracture stages around it; runs written before that column have only the implicit
step's `total_ms`, marked with *), the implicit step's median, the median and max CG iterations, the
largest instrument-force error over the run relative to the reference's peak force (the force
columns of every group named `spatula*`, as a vector per group and step), and whether the
elements removed match the reference's at every step (`removed_elements`). Prints one Markdown
row per run. Steps are matched by number; a run shorter than the reference is an error.
"""
import csv
import math
import statistics
import sys


def load(path):
    with open(f"{path}/steps.csv", newline="") as f:
        return list(csv.DictReader(f))


def forces(rows):
    groups = sorted({k[: -len("_fx_n")] for k in rows[0] if k.endswith("_fx_n") and k.startswith("spatula")})
    return groups, [[[float(r[f"{g}_f{a}_n"] or 0.0) for a in "xyz"] for g in groups] for r in rows]


def main():
    ref = load(sys.argv[1])
    groups, fref = forces(ref)
    peak = max(math.sqrt(sum(c * c for c in f)) for step in fref for f in step)
    print(f"reference {sys.argv[1]}: {len(ref)} steps, groups {groups}, peak force {peak:.4e} N")
    print("| run | median ms | max ms | implicit step median ms | median its | max its | max force error / peak | removed differ (steps) |")
    print("|---|---|---|---|---|---|---|---|")
    for path in sys.argv[2:]:
        rows = load(path)
        if len(rows) < len(ref):
            sys.exit(f"{path}: {len(rows)} steps, the reference has {len(ref)}")
        rows = rows[: len(ref)]
        _, f = forces(rows)
        err = max(
            math.sqrt(sum((a - b) ** 2 for a, b in zip(fa, fb)))
            for sa, sb in zip(f, fref)
            for fa, fb in zip(sa, sb)
        )
        differ = sum(1 for a, b in zip(rows, ref) if a["removed_elements"] != b["removed_elements"])
        scene = "scene_total_ms" in rows[0]
        ms = [float(r["scene_total_ms" if scene else "total_ms"]) for r in rows]
        implicit = [float(r["total_ms"]) for r in rows]
        its = [int(r["cg_iterations"]) for r in rows]
        mark = "" if scene else "*"
        print(
            f"| {path} | {statistics.median(ms):.2f}{mark} | {max(ms):.2f}{mark} | {statistics.median(implicit):.2f} "
            f"| {statistics.median(its):.0f} | {max(its)} | {err / peak:.1e} | {differ} |"
        )


if __name__ == "__main__":
    main()
