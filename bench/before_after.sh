#!/usr/bin/env bash
# Same work with two flock binaries, interleaved, 3 runs each: wall seconds of in-process
# training, the learner's updates and seconds over processes, and `flock bench transport`.
# Usage: bench/before_after.sh OLD_FLOCK NEW_FLOCK [OUT_DIR]
set -euo pipefail
old=$1 new=$2 out=${3:-bench-before-after}
mkdir -p "$out" && cd "$out"
: > results.txt
for i in 1 2 3; do
  for v in before after; do
    bin=$old; [ "$v" = after ] && bin=$new
    rm -rf "ip-$v-$i" "pr-$v-$i"
    s=$(date +%s.%N); "$bin" train --in-process --followers 4 --episodes 400 --out "ip-$v-$i" >/dev/null 2>&1; e=$(date +%s.%N)
    u=$(python3 -c "import json;print(json.load(open('ip-$v-$i/summary.json'))['updates'])")
    echo "inproc $v $i $(echo "$e - $s" | bc) $u" >> results.txt
    "$bin" train --followers 4 --episodes 400 --out "pr-$v-$i" >/dev/null 2>&1
    u=$(python3 -c "import json;d=json.load(open('pr-$v-$i/summary.json'));print(d['updates'], d['seconds'])")
    echo "procs $v $i - $u" >> results.txt
    "$bin" bench transport --followers 4 > "tr-$v-$i.txt" 2>/dev/null
    echo "transport $v $i $(tr '\n' ' ' < "tr-$v-$i.txt")" >> results.txt
  done
done
cat results.txt
