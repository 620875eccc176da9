#!/usr/bin/env bash
# Accuracy and speed of `fabricfit fit` on photos whose answers we know: a held-out synthetic
# set (seed 5005, never used for training; the training set is seed 1, the test set 1001),
# rendered at phone resolution (3072², 16 spp: a sensor pixel integrates its whole footprint,
# and 4 spp left aliasing no camera has), every fourth photo saved as JPEG (quality 92),
# then fitted in each mode. Every step resumes: rerun the script after an interruption.
#
#   scripts/eval-fit.sh [WORK_DIR]              (default WORK_DIR: ./data/eval-fit)
#   COUNT=100 MODES="default no-refine fast no-net best lbfgs" scripts/eval-fit.sh
#   LIMIT_best=40 ...                           (fit only the first 40 photos in mode best)
#   MODES= scripts/eval-fit.sh                  (render the photos, fit none)
#
# Writes WORK_DIR/MODE.jsonl (one report per photo, each with its "truth" check: the loss
# at the true parameters, the novel-view error and the verdict) and WORK_DIR/summary.md (the
# tables of docs/results.md, by scripts/fit-results.py).
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/eval-fit}
COUNT=${COUNT:-100}
MODES=${MODES-default no-refine fast no-net best}
SEED=5005
cargo build --release --locked -q
mkdir -p "$WORK/photos"
# A copy of the binary: rebuilding the checkout mid-run must not change what is measured.
# Its commit is recorded when it is copied (a resumed run keeps both).
if [ ! -x "$WORK/fabricfit" ]; then
  cp target/release/fabricfit "$WORK/fabricfit"
  git rev-parse --short HEAD > "$WORK/commit" 2>/dev/null || true
fi
BIN=$PWD/$WORK/fabricfit
case $WORK in /*) BIN=$WORK/fabricfit ;; esac
start=$(date +%s)
$BIN generate "$WORK/set" --count "$COUNT" --seed $SEED --quiet
# Photos.
for ((i = 0; i < COUNT; i++)); do
  params=$(printf "%s/set/samples/%05d/%08d.json" "$WORK" $((i / 1000)) "$i")
  ext=png; if (( i % 4 == 3 )); then ext=jpg; fi
  photo=$(printf "%s/photos/%04d.%s" "$WORK" "$i" "$ext")
  [ -f "$photo" ] || $BIN render "$params" --size 3072x3072 --spp 16 --seed "$i" -o "$photo" --quiet
done
echo "eval-fit: $COUNT photos ready after $(( $(date +%s) - start )) s"
# Fits: one JSON report per line, resumable per photo.
for mode in $MODES; do
  case $mode in
    default) flags=() ;;
    fast) flags=(--budget fast) ;;
    best) flags=(--budget best) ;;
    no-refine) flags=(--no-refine) ;;
    no-net) flags=(--no-net) ;;
    lbfgs) flags=(--method lbfgs) ;;
    *) echo "unknown mode $mode" >&2; exit 2 ;;
  esac
  mkdir -p "$WORK/fits/$mode"
  out="$WORK/$mode.jsonl"
  touch "$out"
  limit_var="LIMIT_${mode//-/_}"
  limit=${!limit_var:-$COUNT}
  for ((i = 0; i < limit && i < COUNT; i++)); do
    ext=png; if (( i % 4 == 3 )); then ext=jpg; fi
    photo=$(printf "%s/photos/%04d.%s" "$WORK" "$i" "$ext")
    params=$(printf "%s/set/samples/%05d/%08d.json" "$WORK" $((i / 1000)) "$i")
    grep -q "\"photo\":\"$photo\"" "$out" && continue
    # --truth: the report judges the objective and the search at the true parameters.
    line=$($BIN fit "$photo" -o "$WORK/fits/$mode" --truth "$params" --json --quiet "${flags[@]}") || { echo "eval-fit: $mode $photo failed" >&2; continue; }
    echo "$line" >> "$out"
    echo "eval-fit: $mode $i done"
  done
done
if [ -z "$MODES" ]; then
  echo "eval-fit: MODES is empty: photos only"
  exit 0
fi
python3 scripts/fit-results.py "$WORK" $MODES > "$WORK/summary.md"
echo "eval-fit: done in $(( ($(date +%s) - start) / 60 )) min; tables in $WORK/summary.md"
