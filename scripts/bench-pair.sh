#!/usr/bin/env bash
# Two fabricfit binaries timed against each other on the same photos: whole commands
# (decoding and writing included), wall clock and peak memory, each stage from report.json,
# per budget and thread count. On a shared machine whose speed drifts (by 40 % within an
# hour on 2026-12-21), only such paired runs compare: the two binaries alternate photo by
# photo, and each round runs them in the other order (docs/results.md, "Rows streamed,
# crops side by side").
#
#   scripts/bench-pair.sh OLD_BIN NEW_BIN PHOTO... > pairs.txt
#   ROUNDS=3 BUDGETS="default fast" THREADS="2 1" scripts/bench-pair.sh /tmp/old target/release/fabricfit data/eval/photos/000{1,2,5,9}.png
#
# One line per run: label budget threads photo wall_s peak_MiB fit_s, then the stages
# register spectrum start Q-search swap refine draft uncertainty quality, then the loss,
# then the round.
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: scripts/bench-pair.sh OLD_BIN NEW_BIN PHOTO..." >&2; exit 2; }
old=$1 new=$2; shift 2
BUDGETS=${BUDGETS:-default fast}
THREADS=${THREADS:-2 1}
ROUNDS=${ROUNDS:-1}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for budget in $BUDGETS; do
  for threads in $THREADS; do
    for ((round = 1; round <= ROUNDS; round++)); do
      labels="old new"; (( round % 2 == 0 )) && labels="new old"
      for photo in "$@"; do
        for label in $labels; do
          bin=$old; [ "$label" = new ] && bin=$new
          out="$work/out"; rm -rf "$out"
          RAYON_NUM_THREADS=$threads /usr/bin/time -f "%e %M" -o "$work/time" \
            "$bin" fit "$photo" -o "$out" --budget "$budget" --quiet >/dev/null
          b=$(basename "$photo"); b=${b%.*}
          python3 - "$out/$b.fit/report.json" "$(cat "$work/time")" "$label $budget $threads $b" "$round" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
wall, kb = sys.argv[2].split()
t = r["timings"]
stages = ["register_s", "spectrum_s", "start_s", "noise_search_s", "swap_s", "refine_s",
          "draft_s", "uncertainty_s", "quality_s"]
print(sys.argv[3], wall, int(kb) // 1024, f"{t['total_s']:.2f}",
      " ".join(f"{t.get(s, 0.0):.2f}" for s in stages), f"{r['loss']['total']:.5f}", sys.argv[4])
PY
        done
      done
    done
  done
done
