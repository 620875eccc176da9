#!/usr/bin/env python3
"""Time against error from the truth checks: per fit mode (a MODE.jsonl in the work folder,
one `fabricfit fit --truth ... --json` report per photo), the median fit time against the
median novel-view error and the median normalised parameter error, one point per mode, and
a markdown table on stdout.

    scripts/plot-pareto-truth.py WORK_DIR OUT.png MODE[=LABEL]...

Needs matplotlib (e.g. python3 -m venv v && v/bin/pip install matplotlib).
"""
import json
import os
import statistics
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load(work, mode):
    with open(os.path.join(work, mode + ".jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def summary(rows):
    med = lambda xs: statistics.median(xs)  # noqa: E731
    return {
        "photos": len(rows),
        "seconds": med([r["timings"]["total_s"] for r in rows]),
        "novel": med([r["truth"]["novel_view"]["relative_rms"] for r in rows]) * 100,
        "novel90": sorted(r["truth"]["novel_view"]["relative_rms"] for r in rows)[
            int(0.9 * (len(rows) - 1))
        ]
        * 100,
        "param": med([r["truth"]["normalised_error"] for r in rows]),
        "agree": sum(r["truth"]["verdict"] == "agree" for r in rows),
    }


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    work, out = sys.argv[1], sys.argv[2]
    modes = [m.split("=", 1) if "=" in m else (m, m) for m in sys.argv[3:]]
    res = [(label, summary(load(work, mode))) for mode, label in modes]
    print("| fit | photos | median s/fit (with `--truth`) | novel-view error (median / 90 %) | normalised parameter error (median) | agree |")
    print("|---|---|---|---|---|---|")
    for label, s in res:
        print(f"| {label} | {s['photos']} | {s['seconds']:.1f} | {s['novel']:.1f} % / {s['novel90']:.1f} % | {s['param']:.4f} | {s['agree']} |")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, name in [
        (axes[0], "novel", "median novel-view error (%)"),
        (axes[1], "param", "median normalised parameter error"),
    ]:
        xs = [s["seconds"] for _, s in res]
        ys = [s[key] for _, s in res]
        ax.plot(xs, ys, "o", color="#264653")
        for k, ((label, s), x, y) in enumerate(zip(res, xs, ys)):
            # Alternate above and below: the refined modes sit close together.
            offset = (5, 5) if k % 2 == 0 else (5, -11)
            ax.annotate(label, (x, y), textcoords="offset points", xytext=offset, fontsize=8)
        ax.set_xlabel("median fit time (s, 2 cores, with --truth)")
        ax.set_ylabel(name + ", log")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("time against error on the held-out photos")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
