#!/usr/bin/env bash
# Fit real photos with the scene they were taken with, and print a table of the fits'
# quality (SSIM of the whole view, of the crop, of the crop at its best shift within one
# repeat, correlation of log band energies), time, pattern and what was held.
#
#   scripts/fit-real.sh PHOTO_DIR [WORK_DIR]
#
# PHOTO_DIR holds *.png or *.jpg photos and scene.json. Nothing is written into the project:
# the fits go to WORK_DIR (default: ./data/fit-real). Photos whose licence forbids copying
# (see docs/results.md) must stay out of the project; so do images made from them.
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${1:?usage: scripts/fit-real.sh PHOTO_DIR [WORK_DIR]}
WORK=${2:-data/fit-real}
mkdir -p "$WORK"
cargo build --release --locked -q
for photo in "$DIR"/*.png "$DIR"/*.jpg; do
  [ -f "$photo" ] || continue
  name=$(basename "${photo%.*}")
  target/release/fabricfit fit "$photo" --scene "$DIR/scene.json" -o "$WORK" --json --quiet > "$WORK/$name.json"
done
python3 - "$WORK" <<'PY'
import json, os, sys
work = sys.argv[1]
print("| photo | pattern | SSIM whole (4× down) | SSIM crop | crop, best shift | spectrum corr. | residual / contrast | s | held |")
print("|---|---|---|---|---|---|---|---|---|")
for f in sorted(os.listdir(work)):
    if not f.endswith(".json"):
        continue
    r = json.load(open(os.path.join(work, f)))
    q = r["quality"]
    held = ", ".join(h["name"] for h in r["held"]) or "none"
    print(f"| {f[:-5]} | {r['pattern']} | {q['ssim_whole']:.3f} | {q['ssim_crop']:.3f} | {q['ssim_crop_best_shift']:.3f} | {q['spectrum_correlation']:.3f} | {q['residual_over_contrast']:.3f} | {r['timings']['total_s']:.1f} | {held} |")
PY
