#!/usr/bin/env bash
# Render every bundled example on the default cylinder scene and on the plane (a zoomed
# crop shows single yarns), and assemble docs/images/examples.png. Needs Pillow for the
# montage (pip install pillow).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release >/dev/null
tmp=$(mktemp -d)
names="plain twill twill-90 satin satin-90"
for n in $names; do
  ./target/release/fabricfit render "assets/examples/$n.json" -o "$tmp/$n.png" --size 384x384 --spp 16 --quiet
  ./target/release/fabricfit render "assets/examples/$n.json" --scene assets/scenes/plane.json -o "$tmp/$n-plane.png" --size 2048x2048 --spp 4 --quiet
done
python3 - "$tmp" $names <<'PY'
import sys
from PIL import Image, ImageDraw
tmp, names = sys.argv[1], sys.argv[2:]
tile = 384
out = Image.new("RGB", (tile * len(names), tile * 2 + 24), "white")
d = ImageDraw.Draw(out)
for i, n in enumerate(names):
    out.paste(Image.open(f"{tmp}/{n}.png"), (i * tile, 0))
    # 6 mm of fabric at the plane's centre, magnified.
    crop = Image.open(f"{tmp}/{n}-plane.png").crop((1024 - 64, 1024 - 64, 1024 + 64, 1024 + 64))
    out.paste(crop.resize((tile, tile), Image.NEAREST), (i * tile, tile))
    d.text((i * tile + 8, 2 * tile + 6), n, fill="black")
out.save("docs/images/examples.png")
print("docs/images/examples.png")
PY
rm -rf "$tmp"
