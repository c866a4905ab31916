#!/usr/bin/env bash
# Simulator throughput against the numpy baseline, in one run (BENCHMARKS.md).
# Runs `cargo bench -p simulator` RUNS times and the numpy step RUNS times, prints medians
# and ratios. Needs python3 with numpy.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-3}
rust=()
for i in $(seq "$RUNS"); do
  out=$(cargo bench -q -p simulator --bench world_step -- --warm-up-time 1 --measurement-time 3 2>/dev/null)
  # criterion prints "thrpt:  [low est high]" in K/Melem/s; keep the estimate, in elem/s.
  rust+=("$(echo "$out" | awk '/thrpt:.*elem/ { v=$4; u=$5; m=(u ~ /^M/)?1e6:((u ~ /^K/)?1e3:1); printf "%.0f ", v*m }')")
done
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
pair=$(for r in "${rust[@]}"; do echo "$r" | awk '{print $1}'; done | median)
big=$(for r in "${rust[@]}"; do echo "$r" | awk '{print $2}'; done | median)
np_pair=$(python3 bench/numpy_world_step.py --envs 1 --followers 1 --steps 100 --runs "$RUNS" | awk '{print $4}')
np_big=$(python3 bench/numpy_world_step.py --envs 1 --followers 64 --runs "$RUNS" | awk '{print $4}')
np_envs=$(python3 bench/numpy_world_step.py --envs 64 --followers 1 --runs "$RUNS" | awk '{print $4}')
echo "follower control steps/s, single thread, median of $RUNS runs"
printf "%-28s %12s %12s %8s\n" case rust numpy ratio
printf "%-28s %12s %12s %8.1f\n" "1 pair" "$pair" "$np_pair" "$(echo "$pair / $np_pair" | bc -l)"
printf "%-28s %12s %12s %8.1f\n" "64 followers, one world" "$big" "$np_big" "$(echo "$big / $np_big" | bc -l)"
# 64 pair environments: Rust steps 64 separate pair worlds (the pair rate); numpy one array.
printf "%-28s %12s %12s %8.1f\n" "64 pair environments" "$pair" "$np_envs" "$(echo "$pair / $np_envs" | bc -l)"
