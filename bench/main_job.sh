#!/usr/bin/env bash
# The main job of issue 23 (BENCHMARKS.md): `flock train` as the README runs it (DDPG, 3000
# follower-episodes, 2 follower processes) against the main job before issue 23 (CACER-DP,
# 2000 follower-episodes), in turn, RUNS times each in the same sitting. Prints each run's
# training seconds (the summary's `seconds`: processes up to policy written), G_Ave and the
# fraction of test steps in the 40-65 m band, then the medians and the ratio of the medians.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-3}
cargo build -q --release -p flock
F=${CARGO_TARGET_DIR:-target}/release/flock
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
row() { python3 -c "import json; d=json.load(open('$1/summary.json')); print(d['seconds'], d['eval']['g_ave'], d['eval']['in_band_fraction'])"; }
for i in $(seq "$RUNS"); do
  $F train --out "$tmp/new$i" >/dev/null 2>"$tmp/new$i.err" || { cat "$tmp/new$i.err" >&2; exit 1; }
  echo "new $(row "$tmp/new$i")" | tee -a "$tmp/rows"
  $F train --method cacer-dp --episodes 2000 --out "$tmp/old$i" >/dev/null 2>"$tmp/old$i.err" || { cat "$tmp/old$i.err" >&2; exit 1; }
  echo "old $(row "$tmp/old$i")" | tee -a "$tmp/rows"
done
python3 - "$tmp/rows" <<'PY'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1])]
for name, label in [("new", "flock train (DDPG, 3000 episodes)"), ("old", "flock train --method cacer-dp --episodes 2000 (before)")]:
    r = [(float(s), float(g), float(b)) for n, s, g, b in rows if n == name]
    print(f"{label}: training {statistics.median(x[0] for x in r):.1f} s, G_Ave {statistics.median(x[1] for x in r):.2f}, "
          f"in band {100 * statistics.median(x[2] for x in r):.1f} % (median of {len(r)}; in band per run: "
          + ", ".join(f"{100 * x[2]:.1f} %" for x in r) + ")")
new = statistics.median(float(s) for n, s, _, _ in rows if n == "new")
old = statistics.median(float(s) for n, s, _, _ in rows if n == "old")
print(f"training time, new / before: {new / old:.2f}")
PY
