#!/usr/bin/env bash
# Speed of `fabricfit fit` as a user meets it: whole commands (decoding the photo and writing
# the results included) on held-out photos, each stage from report.json, peak memory, 1
# against 2 threads, and a batch as photos per minute, one fit at a time against fits side by
# side (`--jobs`). Run it on an idle machine: nothing else may share the cores.
#
#   scripts/bench-fit.sh PHOTO... > table.md
#   BUDGETS="default fast" THREADS="2 1" BATCH_JOBS="1 2" scripts/bench-fit.sh data/eval/photos/000{1,2,5}.png
#
# Prints markdown tables (the "Fit: where the time goes" section of docs/results.md).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { echo "usage: scripts/bench-fit.sh PHOTO..." >&2; exit 2; }
BUDGETS=${BUDGETS:-default fast}
THREADS=${THREADS:-2 1}
BATCH_JOBS=${BATCH_JOBS:-1 2}
cargo build --release --locked -q
BIN=$PWD/target/release/fabricfit
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# One whole command: wall seconds, peak MiB, and the report's stage timings.
run() { # budget threads photo
  local out="$work/$1-$2"
  rm -rf "$out"
  RAYON_NUM_THREADS=$2 /usr/bin/time -f "%e %M" -o "$work/time" \
    "$BIN" fit "$3" -o "$out" --budget "$1" --quiet >/dev/null
  local b; b=$(basename "$3"); b=${b%.*}
  python3 - "$out/$b.fit/report.json" "$(cat "$work/time")" "$1" "$2" "$b" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
wall, kb = sys.argv[2].split()
t = r["timings"]
stages = ["register_s", "spectrum_s", "start_s", "noise_search_s", "refine_s", "uncertainty_s", "quality_s"]
cells = [sys.argv[5], sys.argv[3], sys.argv[4], wall, f"{int(kb) / 1024:.0f}", f"{t['total_s']:.1f}"]
cells += [f"{t[s]:.2f}" for s in stages]
print("| " + " | ".join(cells) + " |")
PY
}

echo "| photo | budget | threads | whole command (s) | peak memory (MiB) | fit (s) | register | spectrum | start | Q search | refine | uncertainty | quality |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for budget in $BUDGETS; do
  for threads in $THREADS; do
    for photo in "$@"; do run "$budget" "$threads" "$photo"; done
  done
done

echo
echo "| batch of photos | --jobs | threads per fit | wall (s) | photos per minute |"
echo "|---|---|---|---|---|"
cores=$(nproc)
for jobs in $BATCH_JOBS; do
  out="$work/batch-$jobs"
  rm -rf "$out"
  start=$(date +%s.%N)
  "$BIN" fit "$@" -o "$out" --jobs "$jobs" --quiet >/dev/null
  end=$(date +%s.%N)
  python3 -c "
n, j, c, s = $#, $jobs, $cores, $end - $start
print(f'| {n} | {j} | {max(c // j, 1)} | {s:.1f} | {60 * n / s:.1f} |')"
done
