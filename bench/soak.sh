#!/usr/bin/env bash
# Soak (issue 32, item 4): a long `flock fly` with FOLLOWERS follower processes, paced by
# `--realtime SPEEDUP` so that it lasts DURATION while using little CPU; every INTERVAL
# seconds it samples the resident memory of every process of the run by kind (fly, the
# launcher; simulator; leader; follower1..N) and the iceoryx2 files in /dev/shm and
# /tmp/iceoryx2, then prints a summary: RSS per kind at minute 1, at the end and the max,
# shared-memory files at start, minute 1 and end, and what the run left behind.
#
# Usage: bench/soak.sh DURATION OUT_DIR      DURATION in seconds, or with a suffix: 90s, 2m, 1h
#
# Environment:
#   FLOCK      the flock command (default: `flock` on PATH, else `cargo run --release -p flock --`)
#   FOLLOWERS  follower processes (8)        SPEEDUP   `--realtime` speed-up (10: 10 steps/s)
#   INTERVAL   seconds between samples (10)  POLICY    follower policy (imitation)
#   DOMAIN     shared-memory domain of the run (FLOCK_SHM_DOMAIN; default soak<pid>), so that
#              its files are told apart from other runs' on the same machine; DOMAIN=default
#              runs in iceoryx2's default domain (then only the machine-wide counts exist)
#   RECORD     1 to keep the run's recording (OUT_DIR/run/recording.mcap); default --no-record
#
# Episodes: a test-family episode is 120 control steps, so the run flies
# ceil(DURATION * SPEEDUP / 120) episodes. Should it outlast DURATION by more than 10 %
# (plus 2 min), it is stopped with SIGINT and the summary says so.
#
# OUT_DIR gets: samples.csv (t_s,kind,pid,rss_kib,rss_anon_kib,cpu_s,files,bytes: one row
# per process per sample, and per sample one row per shared-memory scope, kind shm:<scope>,
# with files and bytes instead of the process columns), samples-per-minute.csv (the same,
# one sample a minute), shm-before.txt / shm-after.txt (the file names), fly.log, and
# summary.txt (what is printed at the end).
# Shared-memory scopes: devshm_all = /dev/shm/iox2* (every run on the machine),
# devshm_run = /dev/shm/iox2_<DOMAIN>_*, tmp_all / tmp_run the same under /tmp/iceoryx2.
set -euo pipefail
[ $# -eq 2 ] || { sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
dur=$1 out=$2
case $dur in
  *h) dur=$(( ${dur%h} * 3600 )) ;; *m) dur=$(( ${dur%m} * 60 )) ;; *s) dur=${dur%s} ;;
esac
[[ $dur =~ ^[0-9]+$ && $dur -gt 0 ]] || { echo "soak: bad duration $1" >&2; exit 2; }
FOLLOWERS=${FOLLOWERS:-8} SPEEDUP=${SPEEDUP:-10} INTERVAL=${INTERVAL:-10} POLICY=${POLICY:-imitation}
DOMAIN=${DOMAIN:-soak$$}
if [ -n "${FLOCK:-}" ]; then read -r -a flock <<< "$FLOCK"
elif command -v flock >/dev/null && flock --help 2>/dev/null | grep -q 'UAV'; then flock=(flock)
else flock=(cargo run --release -p flock --); fi
mkdir -p "$out"
out=$(cd "$out" && pwd)
episodes=$(( (dur * SPEEDUP + 119) / 120 ))
record=(--no-record); [ "${RECORD:-0}" = 1 ] && record=(--out "$out/run")
cmd=("${flock[@]}" fly --policy "$POLICY" --followers "$FOLLOWERS" --episodes "$episodes" --realtime "$SPEEDUP" "${record[@]}")
if [ "$DOMAIN" = default ]; then runpfx=''; else runpfx="iox2_${DOMAIN}_"; export FLOCK_SHM_DOMAIN=$DOMAIN; fi

csv=$out/samples.csv
echo 't_s,kind,pid,rss_kib,rss_anon_kib,cpu_s,files,bytes' > "$csv"
tick=$(getconf CLK_TCK)

# iceoryx2 files: names under /dev/shm and (recursively) /tmp/iceoryx2, one a line.
shopt -s nullglob globstar
shm_list() { local f; for f in /dev/shm/iox2*; do echo "${f#/dev/shm/}"; done; }
tmp_list() { local f; for f in /tmp/iceoryx2/**/iox2*; do [ -f "$f" ] && echo "${f#/}"; done; }
count() { # "files bytes" of the paths given (apparent size; a file gone meanwhile is not counted)
  [ $# -gt 0 ] || { echo "0 0"; return; }
  stat -c %s -- "$@" 2>/dev/null | awk '{n++; b += $1} END {printf "%d %d\n", n, b}'
}
sample_shm() { # $1: t_s
  local -a all=(/dev/shm/iox2*) tmp=(/tmp/iceoryx2/**/iox2*)
  echo "$1,shm:devshm_all,,,,,$(count "${all[@]}" | tr ' ' ,)"
  echo "$1,shm:tmp_all,,,,,$(count "${tmp[@]}" | tr ' ' ,)"
  if [ -n "$runpfx" ]; then
    all=(/dev/shm/"$runpfx"*) tmp=(/tmp/iceoryx2/**/"$runpfx"*)
    echo "$1,shm:devshm_run,,,,,$(count "${all[@]}" | tr ' ' ,)"
    echo "$1,shm:tmp_run,,,,,$(count "${tmp[@]}" | tr ' ' ,)"
  fi
}
descendants() { # every process below $1, $1 included
  local -a todo=("$1"); local p
  while [ ${#todo[@]} -gt 0 ]; do
    p=${todo[0]} todo=("${todo[@]:1}")
    echo "$p"
    todo+=($(ps -o pid= --ppid "$p" 2>/dev/null || true))
  done
}
kind_of() { # the flock subcommand of process $1 (follower<id> for a follower), or nothing
  local -a a; local i k=''
  mapfile -d '' -t a 2>/dev/null < "/proc/$1/cmdline" || return 0
  for ((i = 1; i < ${#a[@]}; i++)); do
    case ${a[i]} in
      fly|simulator|leader|learner|gateway) k=${a[i]}; break ;;
      follower) k=follower; break ;;
    esac
  done
  [ "${a[0]##*/}" = cargo ] && return 0
  if [ "$k" = follower ]; then
    for ((; i < ${#a[@]}; i++)); do [ "${a[i]}" = --id ] && { k=follower${a[i+1]}; break; }; done
  fi
  echo "$k"
}
sample_procs() { # $1: t_s, $2: root pid
  local p k rss anon st
  for p in $(descendants "$2"); do
    k=$(kind_of "$p"); [ -n "$k" ] || continue
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$p/status" 2>/dev/null) || continue
    anon=$(awk '/^RssAnon:/ {print $2}' "/proc/$p/status" 2>/dev/null) || continue
    [ -n "$rss" ] || continue
    st=$(cut -d')' -f2 "/proc/$p/stat" 2>/dev/null) || continue
    read -r -a st <<< "$st" # utime and stime are fields 14 and 15 of stat, 12 and 13 here
    echo "$1,$k,$p,$rss,$anon,$(awk -v u="${st[11]}" -v s="${st[12]}" -v t="$tick" 'BEGIN {printf "%.2f", (u + s) / t}'),,"
  done
}

{ shm_list; tmp_list; } > "$out/shm-before.txt"
sample_shm -1 >> "$csv" # t_s = -1: before the run starts
{
  echo "soak: $(date -u +%FT%TZ) on $(nproc) cores, for ${dur}s, sampling every ${INTERVAL}s"
  echo "soak: ${cmd[*]}   (FLOCK_SHM_DOMAIN=${FLOCK_SHM_DOMAIN:-<default>})"
} | tee "$out/summary.txt"

t0=$(date +%s)
"${cmd[@]}" > "$out/fly.log" 2>&1 &
fly=$!
trap 'kill -INT $fly 2>/dev/null; exit 130' INT TERM
limit=$(( dur + dur / 10 + 120 )) stopped=''
next=0
while kill -0 "$fly" 2>/dev/null; do
  t=$(( $(date +%s) - t0 ))
  if [ "$t" -ge "$next" ]; then
    { sample_procs "$t" "$fly"; sample_shm "$t"; } >> "$csv"
    next=$(( next + INTERVAL ))
  fi
  if [ "$t" -ge "$limit" ] && [ -z "$stopped" ]; then
    stopped="stopped with SIGINT at ${t}s (limit ${limit}s)"; kill -INT "$fly" 2>/dev/null || true
  fi
  sleep 1
done
set +e; wait "$fly"; rc=$?; set -e
trap - INT TERM
t_end=$(( $(date +%s) - t0 ))
sleep 2
{ shm_list; tmp_list; } > "$out/shm-after.txt"
sample_shm after >> "$csv"

python3 - "$out" "$rc" "$t_end" "$runpfx" "$stopped" <<'EOF' | tee -a "$out/summary.txt"
import csv, sys, collections
out, rc, t_end, runpfx, stopped = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
rows = list(csv.DictReader(open(f"{out}/samples.csv")))
ts = sorted({int(r["t_s"]) for r in rows if r["t_s"] not in ("-1", "after")})
with open(f"{out}/samples-per-minute.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=rows[0].keys())
    w.writeheader()
    keep = {t for t in ts if t % 60 < 10} | {ts[-1]} if ts else set()
    w.writerows(r for r in rows if r["t_s"] in ("-1", "after") or int(r["t_s"]) in keep)
print(f"flock fly exited with {rc} after {t_end}s{'; ' + stopped if stopped else ''}")
def at(series, t):  # the value of the first sample at or after t (else the last)
    for tt, v in series:
        if tt >= t:
            return tt, v
    return series[-1]
def slope(series):  # least squares, per hour, from minute 1 on
    s = [(t, v) for t, v in series if t >= 60] or series
    n = len(s)
    if n < 2:
        return 0.0
    mt = sum(t for t, _ in s) / n; mv = sum(v for _, v in s) / n
    d = sum((t - mt) ** 2 for t, _ in s)
    return sum((t - mt) * (v - mv) for t, v in s) / d * 3600 if d else 0.0
procs = collections.defaultdict(list)
anon = collections.defaultdict(list)
cpu = {}
pids = collections.defaultdict(set)
for r in rows:
    if r["kind"].startswith("shm:") or r["t_s"] in ("-1", "after"):
        continue
    t = int(r["t_s"])
    procs[r["kind"]].append((t, int(r["rss_kib"])))
    anon[r["kind"]].append((t, int(r["rss_anon_kib"])))
    cpu[r["kind"]] = float(r["cpu_s"])
    pids[r["kind"]].add(r["pid"])
def order(k):
    base = {"fly": 0, "simulator": 1, "leader": 2}
    return (base.get(k, 3), int(k[8:]) if k.startswith("follower") and k[8:].isdigit() else 0, k)
print()
print("RSS (VmRSS, KiB); 'anon' is RssAnon, the process's own heap and stack; growth is the")
print("least-squares slope from minute 1 on, in KiB per hour; flat: end within 5 % of minute 1")
print(f"{'kind':<12}{'pids':>5}{'min 1':>9}{'end':>9}{'max':>9}{'end/min1':>10}{'KiB/h':>8}"
      f"{'anon m1':>9}{'anon end':>9}{'anon KiB/h':>11}{'cpu s':>8}  flat")
summary = []
for k in sorted(procs, key=order):
    s, a = procs[k], anon[k]
    (_, m1), (_, end), mx = at(s, 60), s[-1], max(v for _, v in s)
    (_, a1), (_, aend) = at(a, 60), a[-1]
    pct = (end - m1) / m1 * 100 if m1 else 0.0
    flat = abs(pct) <= 5
    summary.append((k, m1, end, mx, pct, slope(s), a1, aend, slope(a), cpu[k], flat))
    print(f"{k:<12}{len(pids[k]):>5}{m1:>9}{end:>9}{mx:>9}{pct:>+9.1f}%{slope(s):>8.0f}"
          f"{a1:>9}{aend:>9}{slope(a):>11.0f}{cpu[k]:>8.1f}  {'yes' if flat else 'NO'}")
# "end" of the files: the last sample in which the run's processes (not only fly) lived
live = [t for k, s in procs.items() if k != "fly" for t, _ in s]
t_live = max(live) if live else (ts[-1] if ts else 0)
shm = collections.defaultdict(dict)
for r in rows:
    if r["kind"].startswith("shm:"):
        shm[r["kind"][4:]][r["t_s"]] = (int(r["files"]), int(r["bytes"]))
print()
print("iceoryx2 files (count / bytes, apparent size): before the run, minute 1, end (last")
print(f"sample with the run's processes alive, t = {t_live} s), after it (2 s after exit)")
for scope, d in shm.items():
    ser = sorted((int(t), v) for t, v in d.items() if t not in ("-1", "after") and int(t) <= t_live)
    b, (_, m1), (_, e), af = d.get("-1", (0, 0)), at(ser, 60), ser[-1], d.get("after", (0, 0))
    print(f"  {scope:<12} before {b[0]:>4} / {b[1]:>9}  min 1 {m1[0]:>4} / {m1[1]:>9}  "
          f"end {e[0]:>4} / {e[1]:>9}  after {af[0]:>4} / {af[1]:>9}")
before = set(open(f"{out}/shm-before.txt").read().split())
after = set(open(f"{out}/shm-after.txt").read().split())
left, gone = sorted(after - before), sorted(before - after)
mine = [f for f in left if runpfx and f.rsplit("/", 1)[-1].startswith(runpfx)]
print()
print(f"files left after the run that were not there before: {len(left)} "
      f"({len(mine)} of this run's domain, {len(left) - len(mine)} of other runs on the machine); "
      f"gone meanwhile: {len(gone)}")
for f in mine:
    print(f"  left by this run: {f}")
with open(f"{out}/summary.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["kind", "rss_min1_kib", "rss_end_kib", "rss_max_kib", "end_vs_min1_pct", "rss_slope_kib_per_h",
                "anon_min1_kib", "anon_end_kib", "anon_slope_kib_per_h", "cpu_s", "flat"])
    for k, m1, end, mx, pct, sl, a1, aend, asl, c, flat in summary:
        w.writerow([k, m1, end, mx, f"{pct:.1f}", f"{sl:.0f}", a1, aend, f"{asl:.0f}", f"{c:.1f}", flat])
    for scope, d in shm.items():
        ser = sorted((int(t), v) for t, v in d.items() if t not in ("-1", "after") and int(t) <= t_live)
        (_, m1), (_, e) = at(ser, 60), ser[-1]
        b, af = d.get("-1", (0, 0)), d.get("after", (0, 0))
        w.writerow([f"shm:{scope}", "files before/min1/end/after", b[0], m1[0], e[0], af[0]])
        w.writerow([f"shm:{scope}", "bytes before/min1/end/after", b[1], m1[1], e[1], af[1]])
EOF
echo "soak: raw samples in $out/samples.csv, one a minute in $out/samples-per-minute.csv" | tee -a "$out/summary.txt"
tail -n 6 "$out/fly.log" | sed 's/^/fly: /' | tee -a "$out/summary.txt"
exit "$rc"
