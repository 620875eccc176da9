#!/usr/bin/env bash
# Gaps between yarns fitted from photos (docs/fit.md §5e): renders of the five built-in
# weaves with every other parameter from Table 2 and both yarn systems narrower than their
# cells (`{"gaps": {"share": 1.0}}`: widths uniform in [0.55, 0.9], warp and weft
# independent), rendered at phone resolution (3072², 16 spp) and fitted with `--truth`.
# Every step resumes: rerun the script after an interruption.
#
#   scripts/eval-gaps.sh [WORK_DIR] [COUNT]     (default: ./data/eval-gaps, 12 photos)
#
# Writes WORK_DIR/fits.jsonl (one report per photo) and WORK_DIR/summary.md: per photo the
# true and fitted widths, whether the residual showed gaps, whether the widths entered,
# the pattern, and the novel-view error.
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/eval-gaps}
COUNT=${2:-12}
SEED=9009
source scripts/synthetic-fits.sh
fit_synthetic_set eval-gaps "$WORK" "$COUNT" "$SEED" '{"gaps": {"share": 1.0}}'
python3 - "$WORK" > "$WORK/summary.md" <<'PY'
import glob, json, os, statistics, sys
work = sys.argv[1]
rows = []
for line in open(os.path.join(work, "fits.jsonl")):
    r = json.loads(line)
    stem = os.path.splitext(os.path.basename(r["photo"]))[0]
    i = int(stem)
    truth = json.load(open(f"{work}/set/samples/{i // 1000:05d}/{i:08d}.json"))
    fit = json.load(open(glob.glob(f"{work}/fits/{stem}.fit/params.json")[0]))
    g = r.get("gaps") or {}
    t = r.get("truth") or {}
    tw = [truth[s].get("width", 1.0) for s in ("warp", "weft")]
    fw = [fit[s].get("width", 1.0) for s in ("warp", "weft")]
    rows.append({
        "i": i,
        "pattern": f"{fit['pattern'] if isinstance(fit['pattern'], str) else 'draft'} / {truth['pattern']}",
        "true": tw,
        "fitted": fw,
        "shown": bool(g),
        "entered": g.get("entered", False),
        "error": max(abs(a - b) for a, b in zip(fw, tw)),
        "novel": (t.get("novel_view") or {}).get("relative_rms", float("nan")),
        "verdict": t.get("verdict", "—"),
        "gaps_s": r["timings"].get("gaps_s", 0.0),
        "total_s": r["timings"]["total_s"],
    })
rows.sort(key=lambda x: x["i"])
print(f"# Gaps between yarns ({len(rows)} renders, seed 9009, commit {open(os.path.join(work, 'commit')).read().strip()})\n")
print("| photo | pattern (fit / truth) | true widths | fitted widths | gaps shown | entered | worst width error | novel view | verdict | stage s | total s |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for x in rows:
    w = lambda v: f"{v[0]:.2f} / {v[1]:.2f}"
    print(f"| {x['i']} | {x['pattern']} | {w(x['true'])} | {w(x['fitted'])} | {x['shown']} | {x['entered']} | {x['error']:.3f} | {100 * x['novel']:.1f} % | {x['verdict']} | {x['gaps_s']:.1f} | {x['total_s']:.1f} |")
n = len(rows)
if n:
    med = lambda k: statistics.median(x[k] for x in rows)
    print(f"\nshown {sum(x['shown'] for x in rows)}/{n}, entered {sum(x['entered'] for x in rows)}/{n}, "
          f"worst width error ≤ 0.05 on {sum(x['error'] <= 0.05 for x in rows)}/{n}, median {med('error'):.3f}; "
          f"novel view median {100 * med('novel'):.1f} %; stage {med('gaps_s'):.1f} s median, fit {med('total_s'):.1f} s median")
PY
cat "$WORK/summary.md"
