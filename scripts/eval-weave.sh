#!/usr/bin/env bash
# Weave family on labelled real macro photos (the real-photo issue's development subset):
# fit each photo with --flat and compare the fitted pattern's family (plain / twill / satin;
# a 90° turn counts as the family) with the label in the photo's name.
#
#   scripts/eval-weave.sh PHOTO_DIR [WORK_DIR] [EVERY]
#   RESULT_INFO=.../Resultdata/ResultInfo.txt scripts/eval-weave.sh ...   (repeat sizes too)
#   FABRICFIT=/path/to/fabricfit scripts/eval-weave.sh ...   (another binary; default: this build)
#
# PHOTO_DIR: the fetched repository's TestPicture/ (plainNNN.BMP, twillNNN.BMP, satinNNN.BMP).
# Only odd NNN are used (the even ones are kept for an independent check); EVERY=k keeps
# every k-th of them per family (default 1). Nothing is written into the project: fits go to
# WORK_DIR (default data/eval-weave), with WORK_DIR/results.jsonl and a table on stdout.
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${1:?usage: scripts/eval-weave.sh PHOTO_DIR [WORK_DIR] [EVERY]}
WORK=${2:-data/eval-weave}
EVERY=${3:-1}
mkdir -p "$WORK"
cargo build --release --locked -q
OUT="$WORK/results.jsonl"
: > "$OUT"
for family in plain twill satin; do
  i=0
  for photo in "$DIR"/$family[0-9]*.BMP "$DIR"/$family[0-9]*.bmp; do
    [ -f "$photo" ] || continue
    name=$(basename "${photo%.*}")
    n=$((10#${name//[!0-9]/}))
    [ $((n % 2)) -eq 1 ] || continue
    i=$((i + 1))
    [ $(((i - 1) % EVERY)) -eq 0 ] || continue
    if ${FABRICFIT:-target/release/fabricfit} fit "$photo" --flat -o "$WORK" --json --quiet > "$WORK/$name.json" 2> "$WORK/$name.log"; then
      python3 -c "
import json, sys
r = json.load(open('$WORK/$name.json'))
p = json.load(open('$WORK/$name.fit/params.json'))['pattern']
def draft_family(d):
    # A regular draft: each row the one below it shifted by the same step.
    h, w = len(d), len(d[0])
    if (h, w) == (2, 2):
        return 'plain'
    for step in range(w):
        if all(d[(k + 1) % h] == d[k][-step:] + d[k][:-step] if step else d[(k + 1) % h] == d[k] for k in range(h)):
            return 'twill' if step in (1, w - 1) else 'satin'
    return 'other'
fam = draft_family(p['draft']) if isinstance(p, dict) else r['pattern'].split('-')[0]
size = {'plain': [2, 2], 'twill': [4, 4], 'twill-90': [4, 4], 'satin': [5, 5], 'satin-90': [5, 5]}
rep = [len(p['draft'][0]), len(p['draft'])] if isinstance(p, dict) else size[p]
label = None
if '${RESULT_INFO:-}':
    for line in open('${RESULT_INFO:-}'):
        f = line.split()
        if f and f[0].rsplit('.', 1)[0] == '$name':
            label = [int(f[1]), int(f[2])]
print(json.dumps({'photo': '$name', 'label': '$family', 'pattern': r['pattern'], 'right': fam == '$family',
  'repeat': rep, 'label_repeat': label, 'repeat_right': None if label is None else sorted(rep) == sorted(label),
  'ssim_whole': r['quality']['ssim_whole'], 'spectrum_correlation': r['quality']['spectrum_correlation'],
  'lattice_found': r['quality']['lattice_found'], 'poor': r['quality']['poor'], 'seconds': r['timings']['total_s']}))" >> "$OUT"
    else
      echo "{\"photo\": \"$name\", \"label\": \"$family\", \"pattern\": null, \"right\": false, \"error\": $(python3 -c 'import json,sys; print(json.dumps(open(sys.argv[1]).read().strip()))' "$WORK/$name.log")}" >> "$OUT"
    fi
    tail -n1 "$OUT" >&2
  done
done
python3 - "$OUT" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
print("| family | photos | family right | repeat size right | patterns returned | lattice not found | median SSIM whole |")
print("|---|---|---|---|---|---|---|")
import statistics
for fam in ["plain", "twill", "satin", "all"]:
    rs = [r for r in rows if fam == "all" or r["label"] == fam]
    if not rs:
        continue
    pats = {}
    for r in rs:
        pats[r["pattern"]] = pats.get(r["pattern"], 0) + 1
    ss = [r["ssim_whole"] for r in rs if "ssim_whole" in r]
    rr = [r["repeat_right"] for r in rs if r.get("repeat_right") is not None]
    rep = f"{sum(rr)} of {len(rr)}" if rr else "(no labels)"
    print(f"| {fam} | {len(rs)} | {sum(r['right'] for r in rs)} ({100 * sum(r['right'] for r in rs) / len(rs):.0f} %) | {rep} | "
          f"{', '.join(f'{k} {v}' for k, v in sorted(pats.items(), key=lambda kv: str(kv[0])))} | "
          f"{sum(1 for r in rs if r.get('lattice_found') is False)} | {statistics.median(ss) if ss else float('nan'):.3f} |")
PY
