"""The table of results/flock-alpha (docs/flock-in-one-plane.md, "Since (2026-12-24)"): per flock size N and
kind (bare / + rule), the SPEC-FLOCK.md figures over the seeds' evaluations: in band,
G_Ave and LoS as means over seeds, collisions and episodes with one summed, min separation
the worst episode of all and the mean of the seeds' means; then every seed's row at N = 8.
Usage: python3 table.py EVALS_DIR"""
import json
import pathlib
import re
import sys

evals = pathlib.Path(sys.argv[1])
runs = {}
for f in sorted(evals.glob("*.json")):
    m = re.fullmatch(r"(plain|rule)-seed(\d+)-n(\d+)\.json", f.name)
    if m:
        runs.setdefault((m[1], int(m[3])), []).append((int(m[2]), json.loads(f.read_text())["flock"]))
name = {"plain": "learned flock (DDPG, alpha 0.001)", "rule": "learned flock + rule (DDPG, alpha 0.001)"}
print("| N | policy | in band | G_Ave | collisions (pair-substeps < 3 m) | episodes with one | LoS (< 15 m) | min separation worst / mean (m) |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
mean = lambda xs: sum(xs) / len(xs)
for (kind, n) in sorted(runs, key=lambda k: (k[1], k[0])):
    rs = [r for _, r in runs[(kind, n)]]
    eps = sum(r["episodes"] for r in rs)
    print(
        f"| {n} | {name[kind]} | {100 * mean([r['in_band'] for r in rs]):.1f} % | {mean([r['g_ave'] for r in rs]):.2f} "
        f"| {sum(r['collisions'] for r in rs):,} | {sum(r['episodes_with_collision'] for r in rs)} of {eps} "
        f"| {100 * mean([r['los'] for r in rs]):.2f} % | {min(r['min_separation_worst'] for r in rs):.2f} / "
        f"{mean([r['min_separation_mean'] for r in rs]):.2f} |"
    )
print()
print("| N = 8 | seed | in band | collisions | episodes with one | LoS | mean min separation |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for kind in ("plain", "rule"):
    for seed, r in sorted(runs.get((kind, 8), [])):
        print(
            f"| {name[kind]} | {seed} | {100 * r['in_band']:.1f} % | {r['collisions']:,} | {r['episodes_with_collision']} of {r['episodes']} "
            f"| {100 * r['los']:.2f} % | {r['min_separation_mean']:.2f} m |"
        )
