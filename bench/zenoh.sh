#!/usr/bin/env bash
# Transitions per second the learner's host takes from the flock's host: 4 follower
# processes training (learner.replay_ratio = 0.001, so the learner does next to no updates
# and the figure is the transport's), once all on iceoryx2 in one shared-memory domain, once
# across two gateways over Zenoh/TCP on 127.0.0.1 (two shared-memory domains, as two hosts
# would be). Medians of RUNS runs; wall time from the first process to the learner's exit.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-3}
cargo build -q --release --workspace --bins
B=target/release
T=$(mktemp -d)
printf '[learner]\nreplay_ratio = 0.001\n' > "$T/cfg.toml"
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
now() { date +%s.%N; }
one() { # $1 = direct | zenoh
  local r=zb$$$RANDOM a="" b="" t0 t1
  if [ "$1" = zenoh ]; then a="env FLOCK_SHM_DOMAIN=benchA$$"; b="env FLOCK_SHM_DOMAIN=benchB$$"; fi
  t0=$(now)
  if [ "$1" = zenoh ]; then $a $B/gateway --run-id $r --side learner --followers 4 --idle-exit-ms 500 >/dev/null 2>&1 & fi
  $a $B/learner --run-id $r --followers 4 --config "$T/cfg.toml" --policy-out "$T/p.safetensors" > "$T/l.json" 2>/dev/null &
  local L=$!
  $b $B/simulator --run-id $r --followers 4 --episodes 100 --family train > /dev/null 2>&1 &
  sleep 0.2
  if [ "$1" = zenoh ]; then $b $B/gateway --run-id $r --side flock --idle-exit-ms 500 >/dev/null 2>&1 & fi
  $b $B/leader --run-id $r >/dev/null 2>&1 &
  for k in 1 2 3 4; do $b $B/follower --run-id $r --id $k --train >/dev/null 2>&1 & done
  wait $L; t1=$(now)
  wait
  local n; n=$(python3 -c "import json; print(json.load(open('$T/l.json'))['transitions'])")
  echo "$n / ($t1 - $t0)" | bc -l
}
for mode in direct zenoh; do
  rate=$(for i in $(seq "$RUNS"); do one $mode; done | median)
  printf "  %-7s %8.0f transitions/s (12000 per run)\n" "$mode" "$rate"
done
rm -rf "$T"
