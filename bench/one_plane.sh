#!/usr/bin/env bash
# Issue 24's cost figures (BENCHMARKS.md): a whole control step with and without
# flock.same_altitude at 8 and 64 followers (criterion, `control_step` group), and training
# throughput in one plane with 8 followers over processes against the in-process trainer
# (same formation, same replay ratio; wall clock includes start-up and the final evaluation).
# Medians of RUNS runs, every figure beside its baseline from the same sitting.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-3}
EPISODES=${EPISODES:-800}
cargo build -q --release -p flock
F=${CARGO_TARGET_DIR:-target}/release/flock
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
now() { date +%s.%N; }

echo "control steps, SPEC.md's model against one plane (criterion medians):"
cargo bench -q -p simulator --bench world_step -- control_step 2>/dev/null | grep -E "control_step/|thrpt" || true

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
printf '[flock]\nsame_altitude = true\n' > "$tmp/plane.toml"
rate() { # $1: extra flags; prints updates per wall-clock second of one run
  rm -rf "$tmp/r"
  t0=$(now)
  $F train --method ddpg --followers 8 --episodes "$EPISODES" --config "$tmp/plane.toml" $1 --out "$tmp/r" >/dev/null 2>"$tmp/err" \
    || { cat "$tmp/err" >&2; exit 1; }
  t1=$(now)
  python3 -c "import json; print(json.load(open('$tmp/r/summary.json'))['updates'] / ($t1 - $t0))"
}
echo "training in one plane, DDPG, 8 followers, $EPISODES follower-episodes, median of $RUNS (in turn):"
procs=(); inproc=()
for i in $(seq "$RUNS"); do
  procs+=("$(rate "")")
  inproc+=("$(rate --in-process)")
done
p=$(printf '%s\n' "${procs[@]}" | median)
q=$(printf '%s\n' "${inproc[@]}" | median)
printf "  processes (8 followers):  %6.0f updates/s\n  in-process (8 followers): %6.0f updates/s\n  ratio: %.2f\n" "$p" "$q" "$(echo "$p / $q" | bc -l)"
