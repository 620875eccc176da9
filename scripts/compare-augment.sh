#!/usr/bin/env bash
# Does training on phone-degraded views help? Train two FabricNets with the same small budget
# (the first N samples of the default training split, E epochs), one with the augmentations
# and one without, and score both on the held-out test set, clean and degraded.
#   scripts/compare-augment.sh [DATA_DIR] (needs DATA_DIR/train and DATA_DIR/test from
#   scripts/train-default.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-data}
N=${N:-6000}
E=${E:-2}
OUT=${OUT:-$DATA/compare}
mkdir -p "$OUT"
cargo build --release --locked -q
BIN=target/release/fabricfit
for mode in aug noaug; do
  flag=(); [ "$mode" = noaug ] && flag=(--no-augment)
  resume=(); [ -f "$OUT/$mode.state.json" ] && resume=(--resume)
  $BIN train "$DATA/train" -o "$OUT/$mode.safetensors" --epochs "$E" --max-train "$N" --seed 0 "${flag[@]}" "${resume[@]}"
  $BIN train --evaluate "$DATA/test" --weights "$OUT/$mode.safetensors" --json > "$OUT/$mode-clean.json"
  $BIN train --evaluate "$DATA/test" --weights "$OUT/$mode.safetensors" --degraded --json > "$OUT/$mode-degraded.json"
done
for f in "$OUT"/*-clean.json "$OUT"/*-degraded.json; do
  python3 -c "import json,sys; e=json.load(open('$f')); print('$f', round(100*e['pattern_accuracy'],2), '% pattern accuracy')"
done
