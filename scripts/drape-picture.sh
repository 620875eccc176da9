#!/usr/bin/env bash
# The README's picture: a fabric on the draped cloth, rendered by Mitsuba 3 with the exported
# fabricfit BSDF, whole and close up, side by side.
# Usage: scripts/drape-picture.sh PARAMS.json OUT.png [SPP]   (e.g. a fit's params.json)
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { echo "usage: scripts/drape-picture.sh PARAMS.json OUT.png [SPP]" >&2; exit 2; }
PARAMS=$1; OUT=$2; SPP=${3:-64}
VENV=${VENV:-.venv-mitsuba}
[ -x "$VENV/bin/python" ] || scripts/setup-mitsuba.sh "$VENV"
cargo build --release --quiet
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
target/release/fabricfit export "$PARAMS" -o "$WORK/export" --quiet
M="$WORK/export/mitsuba"
# The close-up: the camera and its flash at 0.26 m, 30° field of view.
sed 's|<lookat origin="[^"]*"|<lookat origin="0.06, 0.03, 0.26"|; s|<float name="fov" value="[^"]*"|<float name="fov" value="30"|; s|<point name="position" x="[^"]*" y="[^"]*" z="[^"]*"/>|<point name="position" x="0.07" y="0.03" z="0.26"/>|' \
  "$M/drape.xml" > "$M/close.xml"
"$VENV/bin/python" scripts/mitsuba-render.py "$M/drape.xml" -o "$WORK/whole.exr" --spp "$SPP"
"$VENV/bin/python" scripts/mitsuba-render.py "$M/close.xml" -o "$WORK/close.exr" --spp "$SPP"
"$VENV/bin/python" - "$WORK/whole.exr" "$WORK/close.exr" "$OUT" <<'PY'
import sys
import numpy as np
import mitsuba as mi
mi.set_variant("scalar_rgb")
a, b = (np.array(mi.Bitmap(p), dtype=np.float32)[:, :, :3] for p in sys.argv[1:3])
gap = np.ones((a.shape[0], 8, 3), np.float32)
side = np.concatenate([a, gap, b], axis=1)
out = mi.Bitmap(np.ascontiguousarray(side), mi.Bitmap.PixelFormat.RGB)
out = out.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
out.write(sys.argv[3], quality=85) if sys.argv[3].lower().endswith((".jpg", ".jpeg")) else out.write(sys.argv[3])
PY
echo "wrote $OUT" >&2
