#!/usr/bin/env bash
# Runtime figures of issue 4 (BENCHMARKS.md): lockstep ticks per second of `flock fly` for
# N = 1, 4, 16, 64 follower processes, training throughput of `flock train` with 4 follower
# processes against the in-process trainer with the same formation (`--in-process --followers
# 4`, same replay ratio), and `flock bench transport` (push and weights latency).
# Medians of RUNS runs; wall-clock times include process start-up and the final evaluation.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-3}
cargo build -q --release --workspace --bins
F=target/release/flock
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
now() { date +%s.%N; }
echo "lockstep ticks per second (one tick = one control step of every UAV), median of $RUNS"
for n in 1 4 16 64; do
  eps=$(( n >= 16 ? 10 : 40 ))
  rates=$(for i in $(seq "$RUNS"); do
    t0=$(now); out=$($F fly --json --no-record --policy hold --followers "$n" --episodes "$eps"); t1=$(now)
    steps=$(echo "$out" | python3 -c 'import json,sys; print(json.load(sys.stdin)["steps"])')
    echo "$steps / ($t1 - $t0)" | bc -l
  done | median)
  printf "  %3d followers: %8.0f ticks/s  (%8.0f follower steps/s)\n" "$n" "$rates" "$(echo "$rates * $n" | bc -l)"
done
tmp=$(mktemp -d)
echo "training throughput, cacer-dp, 400 follower-episodes, median of $RUNS"
proc=$(for i in $(seq "$RUNS"); do
  rm -rf "$tmp/p"; t0=$(now); $F train --followers 4 --episodes 400 --out "$tmp/p" >/dev/null 2>"$tmp/p.err" || { cat "$tmp/p.err" >&2; exit 1; }; t1=$(now)
  u=$(python3 -c "import json; print(json.load(open('$tmp/p/summary.json'))['learner']['updates'])")
  echo "$u / ($t1 - $t0)" | bc -l
done | median)
inproc=$(for i in $(seq "$RUNS"); do
  rm -rf "$tmp/i"; t0=$(now); $F train --in-process --followers 4 --episodes 400 --out "$tmp/i" >/dev/null 2>&1; t1=$(now)
  u=$(python3 -c "import json; print(json.load(open('$tmp/i/summary.json'))['updates'])")
  echo "$u / ($t1 - $t0)" | bc -l
done | median)
printf "  processes (4 followers):  %6.0f updates/s\n  in-process (4 followers): %6.0f updates/s\n  ratio: %.2f\n" "$proc" "$inproc" "$(echo "$proc / $inproc" | bc -l)"
rm -rf "$tmp"
for i in $(seq "$RUNS"); do
  echo "flock bench transport, run $i"
  $F bench transport
done
