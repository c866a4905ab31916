#!/usr/bin/env bash
# Issue 24, 2026-12-24: the flock policy trained with the actor's step size alpha 10x smaller
# (alpha.toml: alpha_start 0.001, alpha_min 0.0001; everything else SPEC-FLOCK.md's one
# plane), DDPG, 8 followers, 16,000 follower-episodes, seeds 0-2, in process; then every
# policy evaluated at N = 1..64 (SPEC-FLOCK.md's protocol, 100 test episodes), bare and with
# the separation rule on its roll command (rule:). Resumable: a finished step is skipped.
# Usage: results/flock-alpha/run.sh [OUT]   (FLOCK: the flock binary)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
FLOCK=${FLOCK:-flock}
OUT=${1:-runs/flock-alpha}
mkdir -p "$OUT/evals"
printf '[flock]\nsame_altitude = true\n' > "$OUT/plane.toml"
for seed in 0 1 2; do
  run="$OUT/ddpg-seed$seed"
  [ -f "$run/policy.safetensors" ] ||
    "$FLOCK" train --in-process --method ddpg --followers 8 --episodes 16000 --seed "$seed" --config "$here/alpha.toml" --out "$run"
done
for seed in 0 1 2; do
  for n in 1 2 4 8 16 32 64; do
    for kind in plain rule; do
      s="$OUT/evals/$kind-seed$seed-n$n.json"
      [ -f "$s" ] && continue
      p="$OUT/ddpg-seed$seed/policy.safetensors"
      [ "$kind" = rule ] && p="rule:$p"
      "$FLOCK" eval --policy "$p" --config "$OUT/plane.toml" --followers "$n" --summary "$s" > /dev/null
    done
  done
done
python3 "$here/table.py" "$OUT/evals" > "$OUT/table.md"
cat "$OUT/table.md"
