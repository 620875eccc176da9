#!/usr/bin/env bash
# Yarn colour orders read from photos (docs/fit.md §5d): renders of the five built-in weaves
# with every other parameter from Table 2 and a colour order on every one
# (`{"colour_orders": {"share": 1.0}}`: warp stripes, weft stripes or a check, 2 to 3 colours
# in 2 to 4 runs of 2 to 12 yarns), rendered at phone resolution (3072², 16 spp) and fitted
# with `--truth`. Every step resumes: rerun the script after an interruption.
#
#   scripts/eval-colours.sh [WORK_DIR] [COUNT]     (default: ./data/eval-colours, 12 photos)
#
# Writes WORK_DIR/fits.jsonl (one report per photo) and WORK_DIR/summary.md: per photo the
# truth's orders, whether the residual showed stripes, the orders read, whether they
# entered, whether each system's order equals the truth's up to a shift, and the
# novel-view error.
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/eval-colours}
COUNT=${2:-12}
SEED=8008
source scripts/synthetic-fits.sh
fit_synthetic_set eval-colours "$WORK" "$COUNT" "$SEED" '{"colour_orders": {"share": 1.0}}'
python3 - "$WORK" > "$WORK/summary.md" <<'PY'
import glob, json, os, sys
work = sys.argv[1]
def sequence(y):
    seq = [r["colour"] for r in y.get("colour_order", []) for _ in range(r["yarns"])]
    return seq if any(seq) else []
def reduce(s):
    n = len(s)
    p = next((p for p in range(1, n + 1) if n % p == 0 and all(s[i] == s[i % p] for i in range(n))), n)
    return s[:p]
def same(a, b):
    a, b = reduce(a), reduce(b)
    if len(set(a)) <= 1 or len(set(b)) <= 1:
        return len(set(a)) <= 1 and len(set(b)) <= 1
    if len(a) != len(b):
        return False
    n = len(a)
    for d in range(n):
        fw, bw = {}, {}
        if all(fw.setdefault(a[i], b[(i + d) % n]) == b[(i + d) % n] and bw.setdefault(b[(i + d) % n], a[i]) == a[i] for i in range(n)):
            return True
    return False
runs = lambda s: "/".join(f"{r['colour']}×{r['yarns']}" for r in s.get("colour_order", [])) or "—"
rows = []
for line in open(os.path.join(work, "fits.jsonl")):
    r = json.loads(line)
    stem = os.path.splitext(os.path.basename(r["photo"]))[0]
    i = int(stem)
    truth = json.load(open(f"{work}/set/samples/{i // 1000:05d}/{i:08d}.json"))
    fit = json.load(open(glob.glob(f"{work}/fits/{stem}.fit/params.json")[0]))
    co = r.get("colour_orders") or {}
    t = r.get("truth") or {}
    rows.append({
        "i": i,
        "pattern": f"{fit['pattern'] if isinstance(fit['pattern'], str) else 'draft'} / {truth['pattern']}",
        "truth": f"{runs(truth['warp'])} · {runs(truth['weft'])}",
        # The colour stage runs where the one-colour answer left stripes.
        "stripes": bool(co),
        "read": f"{runs(fit['warp'])} · {runs(fit['weft'])}",
        "entered": co.get("entered", False),
        "right": all(same(sequence(fit[s]), sequence(truth[s])) for s in ("warp", "weft")),
        "dens": max(abs(fit[s]["density"] / truth[s]["density"] - 1) for s in ("warp", "weft")),
        "nv": t.get("novel_view", {}).get("relative_rms", float("nan")),
        "verdict": t.get("verdict"),
        "co_s": r["timings"].get("colour_order_s", 0.0),
        "total_s": r["timings"]["total_s"],
    })
n = len(rows)
pct = lambda k: 100.0 * sum(bool(r[k]) for r in rows) / max(n, 1)
med = lambda v: sorted(v)[len(v) // 2] if v else float("nan")
commit = open(os.path.join(work, "commit")).read().strip() if os.path.exists(os.path.join(work, "commit")) else "?"
print(f"# Colour orders read from the photo ({n} photos, commit {commit})\n")
print("| stripes shown | orders entered | both orders right (up to a shift) | median novel-view error | median colour stage s | median fit s |")
print("|---|---|---|---|---|---|")
print(f"| {pct('stripes'):.0f} % | {pct('entered'):.0f} % | {pct('right'):.0f} % | {100 * med([r['nv'] for r in rows]):.1f} % | {med([r['co_s'] for r in rows]):.1f} | {med([r['total_s'] for r in rows]):.1f} |\n")
print("| photo | pattern (fit / truth) | truth's orders (warp · weft) | stripes | fitted orders | entered | right | density error | novel view | verdict | colour s |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for r in sorted(rows, key=lambda r: r["i"]):
    print(f"| {r['i']} | {r['pattern']} | {r['truth']} | {r['stripes']} | {r['read']} | {r['entered']} | {r['right']} | {100 * r['dens']:.1f} % | {100 * r['nv']:.1f} % | {r['verdict']} | {r['co_s']:.1f} |")
PY
cat "$WORK/summary.md"
