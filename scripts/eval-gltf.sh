#!/usr/bin/env bash
# The glTF approximation against the exact BSDF: each bundled example exported, its drape.xml
# rendered by Mitsuba 3 with the fabricfit BSDF (exact) and its fabric.glb by Blender's Cycles
# in the same view (scripts/gltf-render.py), scored by `fabricfit compare`.
# Usage: scripts/eval-gltf.sh [WORK_DIR] (default data/eval-gltf); SPP=64
# Needs the venvs of scripts/setup-mitsuba.sh (VENV) and scripts/setup-blender.sh (BPY_VENV).
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/eval-gltf}
SPP=${SPP:-64}
VENV=${VENV:-.venv-mitsuba}
BPY_VENV=${BPY_VENV:-.venv-blender}
[ -x "$VENV/bin/python" ] || scripts/setup-mitsuba.sh "$VENV"
[ -x "$BPY_VENV/bin/python" ] || scripts/setup-blender.sh "$BPY_VENV"
cargo build --release --quiet
FF=target/release/fabricfit
mkdir -p "$WORK"
OUT="$WORK/results.jsonl"
: > "$OUT"
for ex in plain twill twill-90 satin satin-90; do
  E="$WORK/$ex.export"
  $FF export "assets/examples/$ex.json" -o "$E" --quiet
  "$VENV/bin/python" scripts/mitsuba-render.py "$E/mitsuba/drape.xml" -o "$WORK/$ex.exact.exr" --spp "$SPP" 2> "$WORK/$ex.exact.log"
  t0=$(date +%s.%N)
  "$BPY_VENV/bin/python" scripts/gltf-render.py "$E/fabric.glb" "$E/mitsuba/drape.xml" -o "$WORK/$ex.gltf.exr" --spp "$SPP" > "$WORK/$ex.gltf.log" 2>&1
  t1=$(date +%s.%N)
  cmp=$($FF compare "$WORK/$ex.gltf.exr" "$WORK/$ex.exact.exr")
  python3 -c "import json,sys; d=json.loads(sys.argv[1]); d.update(name='$ex', cycles_s=$t1-$t0); print(json.dumps(d))" "$cmp" >> "$OUT"
  tail -n1 "$OUT"
done
