#!/usr/bin/env bash
# Fit flat phone flash photos (`fit --flat`) and measure each re-render against its photo as
# the real-photo issue states it: SSIM of the images area-averaged to a quarter of the
# photo's side (examples/ssim_quarter.rs, the answer rendered at 64 spp), beside the
# report's own whole-view SSIM (at 128²) and the crop's log-spectrum correlation.
#
#   scripts/eval-flash.sh PHOTO_DIR [WORK_DIR] [FIT FLAGS...]
#
# PHOTO_DIR holds *.jpg / *.JPG / *.png photos (searched one level down too). Nothing is
# written into the project: fits go to WORK_DIR (default ./data/eval-flash). Photos whose
# licence forbids copying must stay out of the project, and so must images made from them.
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${1:?usage: scripts/eval-flash.sh PHOTO_DIR [WORK_DIR] [FIT FLAGS...]}
WORK=${2:-data/eval-flash}
shift $(( $# >= 2 ? 2 : 1 ))
mkdir -p "$WORK"
cargo build --release --locked -q
cargo build --release --locked -q -p fabric-fit --example ssim_quarter
BIN=target/release/fabricfit
printf '| photo | pattern | SSIM, quarter side | SSIM, 128² (report) | spectrum corr. | both targets |\n'
printf '|---|---|---|---|---|---|\n'
find "$DIR" -maxdepth 2 -type f \( -iname '*.jpg' -o -iname '*.png' \) | sort | while read -r photo; do
  name=$(basename "${photo%.*}")
  out="$WORK/$name.fit"
  [ -f "$out/report.json" ] || "$BIN" fit "$photo" --flat -o "$WORK" --quiet "$@" > /dev/null
  quarter=$(target/release/examples/ssim_quarter "$photo" "$out" 64 | awk '{print $NF}')
  python3 - "$out/report.json" "$name" "$quarter" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); q = r["quality"]; s = float(sys.argv[3])
ok = "yes" if s >= 0.9 and q["spectrum_correlation"] >= 0.8 else "no"
print(f"| {sys.argv[2]} | {r['pattern']} | {s:.3f} | {q['ssim_whole']:.3f} | {q['spectrum_correlation']:.3f} | {ok} |")
PY
done
