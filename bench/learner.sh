#!/usr/bin/env bash
# Issue 14's figures in one sitting: the FMA peak, every method's updates/s before and
# after (the learner bench of two builds, interleaved), the numpy baseline, and the main
# job (`flock train`, processes) against the in-process trainer, interleaved, 3 runs each.
# Usage: bench/learner.sh OLD_UPDATES_BENCH NEW_UPDATES_BENCH NEW_FLOCK [OUT_DIR]
#   the bench binaries are what `cargo bench -p learner --bench updates --no-run` prints.
set -euo pipefail
old=$1 new=$2 flock=$3 out=${4:-bench-learner}
mkdir -p "$out"
"$flock" bench peak --json > "$out/peak.json"
cat "$out/peak.json"
for i in 1 2 3; do
  "$old" --json --rounds 3 > "$out/updates-before-$i.json"
  "$new" --json --rounds 3 > "$out/updates-after-$i.json"
  OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python3 "$(dirname "$0")/numpy_cacer_dp_update.py" > "$out/numpy-$i.txt"
done
for i in 1 2 3; do
  for mode in processes in-process; do
    flag=""; [ "$mode" = in-process ] && flag="--in-process"
    rm -rf "$out/train-$mode-$i"
    "$flock" train $flag --episodes 600 --out "$out/train-$mode-$i" > /dev/null 2>&1
  done
done
python3 - "$out" <<'PY'
import json, sys, statistics as st, glob, os
out = sys.argv[1]
peak = json.load(open(f"{out}/peak.json"))
print(f"FMA peak {peak['flops_per_second']/1e9:.1f} GFLOP/s per core ({peak['lanes']} lanes)")
def runs(v):
    rows = {}
    for f in sorted(glob.glob(f"{out}/updates-{v}-*.json")):
        for c in json.load(open(f))["cases"]:
            rows.setdefault(c["case"], []).append(c)
    return rows
b, a = runs("before"), runs("after")
print(f"{'case':<18}{'before/s':>10}{'after/s':>10}{'x':>6}{'MFLOP':>8}{'% peak':>8}")
for case in a:
    bm = st.median(c["updates_per_second"] for c in b.get(case, [])) if case in b else float("nan")
    am = st.median(c["updates_per_second"] for c in a[case])
    mf = st.median(c["mflop_per_update"] for c in a[case])
    pk = st.median(c["percent_of_peak"] for c in a[case])
    print(f"{case:<18}{bm:>10.0f}{am:>10.0f}{am/bm:>6.2f}{mf:>8.2f}{pk:>7.1f}%")
np_rates = [float(open(f).read().split()[2]) for f in sorted(glob.glob(f"{out}/numpy-*.txt"))]
print("numpy CACER-DP updates/s", np_rates)
rate = {}
for mode in ("processes", "in-process"):
    rate[mode] = []
    for d in sorted(glob.glob(f"{out}/train-{mode}-*")):
        s = json.load(open(f"{d}/summary.json"))
        rate[mode].append(s["updates"] / s["seconds"])
    print(f"flock train {mode}: updates/s {[round(r) for r in rate[mode]]}")
print("processes / in-process (medians):", round(st.median(rate["processes"]) / st.median(rate["in-process"]), 3))
PY
