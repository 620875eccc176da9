#!/usr/bin/env bash
# Weave drafts read from photos (docs/fit.md §5c): random primitive drafts up to 8 x 8
# (`{"patterns": ["draft"]}`: random interlacings, twills, herringbones, baskets, satins),
# with every other parameter from Table 2, rendered at phone resolution (3072², 16 spp) and
# fitted with `--truth`. Every step resumes: rerun the script after an interruption.
#
#   scripts/eval-drafts.sh [WORK_DIR] [COUNT]     (default: ./data/eval-drafts, 24 photos)
#
# Writes WORK_DIR/fits.jsonl (one report per photo) and WORK_DIR/summary.md: the share of
# fits whose draft equals the truth up to a shift, whose lattice (both densities within 2 %)
# is the truth's, and the time the draft stage took.
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/eval-drafts}
COUNT=${2:-24}
SEED=7007
source scripts/synthetic-fits.sh
fit_synthetic_set eval-drafts "$WORK" "$COUNT" "$SEED" '{"patterns": ["draft"]}'
python3 - "$WORK" > "$WORK/summary.md" <<'PY'
import glob, json, os, sys
work = sys.argv[1]
BUILTIN = {
    "plain": [[1, 0], [0, 1]],
    "twill": [[int((j + 4 - k) % 4 != 0) for j in range(4)] for k in range(4)],
    "satin": [[int(j != (2 * k) % 5) for j in range(5)] for k in range(5)],
}
def rot90(d):
    h, w = len(d), len(d[0])
    return [[1 - d[h - 1 - jn][kn] for jn in range(h)] for kn in range(w)]
BUILTIN["twill-90"] = rot90(BUILTIN["twill"])
BUILTIN["satin-90"] = rot90(BUILTIN["satin"])
def draft_of(p):
    return p["draft"] if isinstance(p, dict) else BUILTIN[p]
def smallest(d):
    h, w = len(d), len(d[0])
    ok = lambda pw, ph: all(d[k][j] == d[k % ph][j % pw] for k in range(h) for j in range(w))
    pw = next(x for x in range(1, w + 1) if w % x == 0 and ok(x, h))
    ph = next(x for x in range(1, h + 1) if h % x == 0 and ok(pw, x))
    return [r[:pw] for r in d[:ph]]
def same(a, b):
    a, b = smallest(a), smallest(b)
    h, w = len(a), len(a[0])
    if (h, w) != (len(b), len(b[0])):
        return False
    return any(all(a[k][j] == b[(k + dk) % h][(j + dj) % w] for k in range(h) for j in range(w))
               for dk in range(h) for dj in range(w))
rows = []
for line in open(os.path.join(work, "fits.jsonl")):
    r = json.loads(line)
    stem = os.path.splitext(os.path.basename(r["photo"]))[0]
    i = int(stem)
    truth = json.load(open(f"{work}/set/samples/{i // 1000:05d}/{i:08d}.json"))
    fit = json.load(open(glob.glob(f"{work}/fits/{stem}.fit/params.json")[0]))
    dens = [abs(fit[s]["density"] / truth[s]["density"] - 1) for s in ("warp", "weft")]
    d = r.get("draft") or {}
    rows.append({
        "i": i,
        "size": f"{len(truth['pattern']['draft'][0])}x{len(truth['pattern']['draft'])}",
        "right": same(draft_of(fit["pattern"]), truth["pattern"]["draft"]),
        "lattice": max(dens) < 0.02,
        "entered": d.get("entered", False),
        "draft_s": r["timings"].get("draft_s", 0.0),
        "total_s": r["timings"]["total_s"],
        "verdict": (r.get("truth") or {}).get("verdict"),
    })
n = len(rows)
pct = lambda k: 100.0 * sum(r[k] for r in rows) / max(n, 1)
med = lambda v: sorted(v)[len(v) // 2] if v else float("nan")
print(f"# Drafts read from the photo ({n} photos, commit {open(os.path.join(work, 'commit')).read().strip() if os.path.exists(os.path.join(work, 'commit')) else '?'})\n")
print("| draft right (up to a shift) | lattice right (densities within 2 %) | draft right where the lattice is | read draft entered | median draft stage s | median fit s |")
print("|---|---|---|---|---|---|")
lat = [r for r in rows if r["lattice"]]
right_lat = 100.0 * sum(r["right"] for r in lat) / max(len(lat), 1)
print(f"| {pct('right'):.0f} % | {pct('lattice'):.0f} % | {right_lat:.0f} % ({len(lat)}) | {pct('entered'):.0f} % | {med([r['draft_s'] for r in rows]):.1f} | {med([r['total_s'] for r in rows]):.1f} |\n")
print("| photo | truth size | draft right | lattice right | entered | draft s | verdict |")
print("|---|---|---|---|---|---|---|")
for r in sorted(rows, key=lambda r: r["i"]):
    print(f"| {r['i']} | {r['size']} | {r['right']} | {r['lattice']} | {r['entered']} | {r['draft_s']:.1f} | {r['verdict']} |")
PY
cat "$WORK/summary.md"
