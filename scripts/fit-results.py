#!/usr/bin/env python3
"""Tables of scripts/eval-fit.sh: per mode, the median seconds per fit, the pattern accuracy,
the median and 90th-percentile error of each parameter in natural units (densities in
percent), the median SSIMs, and the truth check (verdicts, novel-view error, the loss at the
truth over the fit's). Standard library only.

    scripts/fit-results.py WORK_DIR MODE...
"""
import json
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fitlib import QUANTITIES, UNITS, errors, pct  # noqa: E402


def truth(work, index):
    path = os.path.join(work, "set", "samples", "%05d" % (index // 1000), "%08d.json" % index)
    with open(path) as f:
        return json.load(f)


def fitted(report_line):
    with open(os.path.join(report_line["output"], "params.json")) as f:
        return json.load(f)


def summarise(work, mode):
    path = os.path.join(work, mode + ".jsonl")
    if not os.path.exists(path):
        return None
    rows = [json.loads(l) for l in open(path) if l.strip()]
    if not rows:
        return None
    errs = {}
    hits = 0
    times, ssim_w, ssim_c, ssim_s, spec = [], [], [], [], []
    poor = 0
    verdicts, novel, novel_spec, ratio, norm_err = {}, [], [], [], []
    restarts = [0, 0]  # run, kept (report.json "texture_restarts")
    for r in rows:
        if r.get("texture_restarts"):
            restarts[0] += 1
            restarts[1] += bool(r["texture_restarts"]["adopted"])
        t_check = r.get("truth")
        if t_check:
            verdicts[t_check["verdict"]] = verdicts.get(t_check["verdict"], 0) + 1
            novel.append(t_check["novel_view"]["relative_rms"])
            novel_spec.append(t_check["novel_view"]["spectrum_correlation"])
            ratio.append(t_check["loss"] / max(t_check["fit_loss"], 1e-12))
            norm_err.append(t_check["normalised_error"])
        i = int(os.path.basename(r["photo"]).split(".")[0])
        t, f = truth(work, i), fitted(r)
        hits += t["pattern"] == f["pattern"]
        for q, e in errors(t, f)[0].items():
            errs.setdefault(q, []).extend(e)
        times.append(r["timings"]["total_s"])
        ssim_w.append(r["quality"]["ssim_whole"])
        ssim_c.append(r["quality"]["ssim_crop"])
        ssim_s.append(r["quality"]["ssim_crop_best_shift"])
        spec.append(r["quality"]["spectrum_correlation"])
        poor += bool(r["quality"]["poor"])
    return {
        "mode": mode, "n": len(rows), "time": statistics.median(times),
        "accuracy": hits / len(rows), "errs": errs,
        "ssim_whole": statistics.median(ssim_w), "ssim_crop": statistics.median(ssim_c),
        "ssim_shift": statistics.median(ssim_s), "spectrum": statistics.median(spec),
        "poor": poor, "verdicts": verdicts, "novel": novel, "novel_spec": novel_spec,
        "ratio": ratio, "norm_err": norm_err, "restarts": restarts,
    }


def main():
    work, modes = sys.argv[1], sys.argv[2:]
    res = [s for s in (summarise(work, m) for m in modes) if s]
    print("| mode | photos | median s/fit | pattern accuracy | median SSIM whole | median SSIM crop | crop, best shift | spectrum corr. | flagged poor |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s in res:
        print(f"| {s['mode']} | {s['n']} | {s['time']:.1f} | {s['accuracy']*100:.1f} % | {s['ssim_whole']:.3f} | {s['ssim_crop']:.3f} | {s['ssim_shift']:.3f} | {s['spectrum']:.3f} | {s['poor']} |")
    print()
    if any(s["novel"] for s in res):
        print("The truth check (report.json \"truth\"): verdicts, the novel-view error (8×8-averaged "
              "linear relative RMS; median / 90th percentile), its log-spectrum correlation, the loss "
              "at the truth over the fit's loss, the normalised parameter error, and the restarts "
              "where the texture was missed (run / kept):")
        print()
        print("| mode | agree | search | objective | novel-view error | novel-view spectrum corr. | truth / fit loss (median) | normalised parameter error | restarts |")
        print("|---|---|---|---|---|---|---|---|---|")
        for s in res:
            if not s["novel"]:
                continue
            n = len(s["novel"])
            v = s["verdicts"]
            cell = lambda k: f"{v.get(k, 0)} ({v.get(k, 0) / n * 100:.0f} %)"
            print(f"| {s['mode']} | {cell('agree')} | {cell('search')} | {cell('objective')} | "
                  f"{pct(s['novel'], 0.5) * 100:.1f} % / {pct(s['novel'], 0.9) * 100:.1f} % | "
                  f"{statistics.median(s['novel_spec']):.3f} | {statistics.median(s['ratio']):.2f} | "
                  f"{statistics.median(s['norm_err']):.3f} | {s['restarts'][0]} / {s['restarts'][1]} |")
        print()
    qs, units = QUANTITIES, UNITS
    print("Median / 90th-percentile absolute error (warp and weft pooled; colour channels pooled):")
    print()
    print("| mode | " + " | ".join(f"{q} ({units[q]})" for q in qs) + " |")
    print("|---|" + "---|" * len(qs))
    for s in res:
        cells = []
        for q in qs:
            e = s["errs"].get(q, [])
            cells.append(f"{pct(e, 0.5):.3g} / {pct(e, 0.9):.3g}")
        print(f"| {s['mode']} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
