#!/usr/bin/env bash
# Reproduce the bundled FabricNet weights (assets/fabricnet/default.safetensors) from scratch:
# generate the training set and a held-out test set (a seed never used for training), train,
# and score the result. Every step resumes where it stopped when the script is rerun.
#
#   scripts/train-default.sh [DATA_DIR]        (default DATA_DIR: ./data)
#   EPOCHS=5 scripts/train-default.sh          (the shipped run used the defaults below)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-data}
EPOCHS=${EPOCHS:-5}
OUT=${OUT:-assets/fabricnet/default.safetensors}
mkdir -p "$DATA" "$(dirname "$OUT")"
cargo build --release --locked -q
BIN=target/release/fabricfit
start=$(date +%s)
# 20,000 training samples (seed 1) and 1,000 test samples (seed 1001) on the default scene.
$BIN generate "$DATA/train" --count 20000 --seed 1
$BIN generate "$DATA/test" --count 1000 --seed 1001
resume=()
if [ -f "${OUT%.safetensors}.state.json" ]; then resume=(--resume); fi
$BIN train "$DATA/train" -o "$OUT" --epochs "$EPOCHS" --batch 32 --lr 2e-3 --val-split 0.1 --seed 0 "${resume[@]}"
$BIN train --evaluate "$DATA/test" --weights "$OUT" --json > "${OUT%.safetensors}.test-clean.json"
$BIN train --evaluate "$DATA/test" --weights "$OUT" --degraded --json > "${OUT%.safetensors}.test-degraded.json"
echo "train-default: $(( ($(date +%s) - start) / 60 )) min in all"
