#!/usr/bin/env python3
"""The truth checks of scripts/eval-fit.sh as a picture: per fit mode (a MODE.jsonl in the
work folder, one report per photo, each with report.json's "truth"), the verdicts as stacked
bars and every photo's novel-view error (truth and answer rendered in a scene the fit never
sees, 8x8-averaged, relative RMS) as dots with its median, on a log axis.

    scripts/plot-truth-checks.py WORK_DIR OUT.png MODE[=LABEL]...

Needs matplotlib (e.g. python3 -m venv v && v/bin/pip install matplotlib).
"""
import json
import os
import statistics
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402

VERDICTS = [("agree", "#2a9d8f"), ("search", "#e9c46a"), ("objective", "#e76f51")]
VISIBLE = 0.03  # fit::VISIBLE_NOVEL_VIEW_ERROR


def load(work, mode):
    rows = []
    with open(os.path.join(work, mode + ".jsonl")) as f:
        for line in f:
            if line.strip():
                t = json.loads(line).get("truth")
                if t:
                    rows.append((t["verdict"], t["novel_view"]["relative_rms"]))
    return rows


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    work, out = sys.argv[1], sys.argv[2]
    modes = [m.split("=", 1) if "=" in m else (m, m) for m in sys.argv[3:]]
    data = [(label, load(work, mode)) for mode, label in modes]
    fig, (ax_v, ax_n) = plt.subplots(1, 2, figsize=(11, 0.6 * len(data) + 2.2), dpi=110)
    ys = list(range(len(data)))[::-1]
    for y, (label, rows) in zip(ys, data):
        left = 0
        for name, colour in VERDICTS:
            k = sum(v == name for v, _ in rows)
            ax_v.barh(y, k, left=left, color=colour, label=name if y == ys[0] else None)
            if k:
                ax_v.text(left + k / 2, y, str(k), ha="center", va="center", fontsize=8)
            left += k
        errs = [e * 100 for _, e in rows]
        ax_n.scatter(errs, [y] * len(errs), s=14, alpha=0.6, color="#264653")
        if errs:
            m = statistics.median(errs)
            ax_n.plot([m, m], [y - 0.3, y + 0.3], color="#e76f51", lw=2)
            ax_n.text(m, y + 0.33, f"{m:.1f} %", ha="center", fontsize=8)
    ax_v.set_yticks(ys)
    ax_v.set_yticklabels([label for label, _ in data])
    ax_n.set_yticks(ys)
    ax_n.set_yticklabels([])
    ax_v.set_xlabel("photos")
    ax_v.set_title("verdict of the truth check")
    ax_v.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=3, fontsize=8)
    ax_n.set_xscale("log")
    ticks = [1, 2, 3, 5, 10, 20, 50]
    ax_n.set_xticks(ticks)
    ax_n.set_xticklabels([str(t) for t in ticks])
    ax_n.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax_n.axvline(VISIBLE * 100, color="grey", ls="--", lw=1)
    ax_n.set_xlabel("novel-view error (%, log; dashed: visible, 3 %)")
    ax_n.set_title("novel-view error per photo (bar: median)")
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main()
