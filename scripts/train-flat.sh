#!/usr/bin/env bash
# Reproduce the flat capture's FabricNet weights (assets/fabricnet/flat.safetensors): a
# training set and a held-out test set rendered on the canonical flat scene
# (assets/scenes/plane.json: the sample lying flat, the camera 10 cm straight above it, the
# flash 1 cm beside the lens; at its centre the crop has the default cylinder scene's
# millimetres per pixel, docs/net.md), the default weights fine-tuned on it, and both scored.
# Every step resumes where it stopped when the script is rerun.
#
#   scripts/train-flat.sh [DATA_DIR]        (default DATA_DIR: ./data)
#   COUNT=10000 EPOCHS=3 scripts/train-flat.sh     (the shipped run used the defaults below)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-data}
COUNT=${COUNT:-10000}
EPOCHS=${EPOCHS:-3}
OUT=${OUT:-assets/fabricnet/flat.safetensors}
SCENE=assets/scenes/plane.json
mkdir -p "$DATA" "$(dirname "$OUT")"
cargo build --release --locked -q
BIN=target/release/fabricfit
start=$(date +%s)
$BIN generate "$DATA/flat-train" --count "$COUNT" --seed 2 --scene "$SCENE"
$BIN generate "$DATA/flat-test" --count 1000 --seed 1002 --scene "$SCENE"
resume=()
if [ -f "${OUT%.safetensors}.state.json" ]; then resume=(--resume); fi
$BIN train "$DATA/flat-train" -o "$OUT" --init assets/fabricnet/default.safetensors \
  --epochs "$EPOCHS" --batch 32 --lr 1e-3 --val-split 0.1 --seed 0 "${resume[@]}"
$BIN train --evaluate "$DATA/flat-test" --weights "$OUT" --json > "${OUT%.safetensors}.test-clean.json"
$BIN train --evaluate "$DATA/flat-test" --weights "$OUT" --degraded --json > "${OUT%.safetensors}.test-degraded.json"
# The default (cylinder) weights on the same flat test set, for comparison.
$BIN train --evaluate "$DATA/flat-test" --json > "$DATA/flat-test.default-weights.json"
echo "train-flat: $(( ($(date +%s) - start) / 60 )) min in all"
