#!/usr/bin/env bash
# Mitsuba 3 against fabricfit in the same scene, for the five bundled examples, with their
# noise and without it (noise_level 0): `fabricfit export`, Mitsuba's render of scene.xml
# (scripts/mitsuba-render.py), fabricfit's render of the same scene, and `fabricfit compare`
# (8x8-averaged relative RMS, log-spectrum correlation). Both renders are linear and unclamped.
# Also renders each drape.xml and times everything.
#
# Usage: scripts/eval-export.sh [WORK_DIR] (default data/eval-export); SPP=256 SIZE=512x512
# Needs scripts/setup-mitsuba.sh's venv (VENV=.venv-mitsuba). Writes WORK_DIR/results.jsonl.
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/eval-export}
SPP=${SPP:-64}
SIZE=${SIZE:-512x512}
VENV=${VENV:-.venv-mitsuba}
PY="$VENV/bin/python"
[ -x "$PY" ] || scripts/setup-mitsuba.sh "$VENV"
cargo build --release --quiet
FF=target/release/fabricfit
mkdir -p "$WORK"
# The capture scene without its sensor clamp, at the comparison's size.
python3 - "$WORK/scene.json" "$SIZE" <<'PY'
import json, sys
s = json.load(open("assets/scenes/cylinder.json"))
s["image"]["clamp"] = None
w, h = sys.argv[2].split("x")
s["camera"]["width"], s["camera"]["height"] = int(w), int(h)
json.dump(s, open(sys.argv[1], "w"), indent=2)
PY
OUT="$WORK/results.jsonl"
: > "$OUT"
for ex in plain twill twill-90 satin satin-90; do
  for noise in with without; do
    name="$ex-$noise"
    params="$WORK/$name.json"
    if [ "$noise" = without ]; then
      python3 -c "import json,sys; p=json.load(open('assets/examples/$ex.json')); p['noise_level']=0; json.dump(p,open('$params','w'),indent=2)"
    else
      cp "assets/examples/$ex.json" "$params"
    fi
    t0=$(date +%s.%N)
    $FF export "$params" -o "$WORK/$name.export" --scene "$WORK/scene.json" --quiet
    t1=$(date +%s.%N)
    "$PY" scripts/mitsuba-render.py "$WORK/$name.export/mitsuba/scene.xml" -o "$WORK/$name.mitsuba.exr" --spp "$SPP" 2> "$WORK/$name.mitsuba.log"
    t2=$(date +%s.%N)
    $FF render "$params" --scene "$WORK/scene.json" --spp "$SPP" -o "$WORK/$name.fabricfit.exr" --quiet
    t3=$(date +%s.%N)
    "$PY" scripts/mitsuba-render.py "$WORK/$name.export/mitsuba/drape.xml" -o "$WORK/$name.drape.png" --spp 64 2> "$WORK/$name.drape.log"
    t4=$(date +%s.%N)
    cmp=$($FF compare "$WORK/$name.mitsuba.exr" "$WORK/$name.fabricfit.exr")
    python3 - "$name" "$cmp" "$t0" "$t1" "$t2" "$t3" "$t4" >> "$OUT" <<'PY'
import json, sys
name, cmp, t = sys.argv[1], json.loads(sys.argv[2]), [float(x) for x in sys.argv[3:]]
cmp.update(name=name, export_s=t[1]-t[0], mitsuba_s=t[2]-t[1], fabricfit_s=t[3]-t[2], drape_s=t[4]-t[3])
print(json.dumps(cmp))
PY
    tail -n1 "$OUT"
  done
done
