#!/usr/bin/env bash
# flock_rl's speed from Python against numpy and against flock's own Rust rate, in one
# sitting (BENCHMARKS.md, issue 25). Needs flock_rl installed (pip install ./python).
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-5}
echo "== Rust, no Python: cargo bench -p simulator --bench world_step (single thread)"
cargo bench -q -p simulator --bench world_step -- --warm-up-time 1 --measurement-time 3 \
  'world_step/1_followers|pairs_together' 2>/dev/null | grep -E '^(world_step|pairs_together)|thrpt:' | grep -v '%'
echo "== Python (bench/python_env.py, median of $RUNS runs)"
python3 bench/python_env.py --runs "$RUNS"
