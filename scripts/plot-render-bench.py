#!/usr/bin/env python3
"""Plot the renderer's speed versus error from docs/results.md (written by bench-render.sh)
into docs/images/render-speed-vs-error.png ($RESULTS and $IMAGES override the two).
Needs matplotlib (pip install matplotlib)."""
import os, pathlib, re
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

root = pathlib.Path(__file__).resolve().parent.parent
text = pathlib.Path(os.environ.get("RESULTS", root / "docs/results.md")).read_text()
section = re.search(r"<!-- bench-render:start -->(.*?)<!-- bench-render:end -->", text, re.S).group(1)
rows = []
for line in section.splitlines():
    m = re.match(r"\|\s*(\d+)²\s*\|\s*(\d+)\s*\|\s*([\d.]+)\s*\|\s*([\d.]+)\s*\|\s*([\d.]+)\s*\|", line)
    if m:
        res, spp, tv, tj, err = m.groups()
        rows.append((int(res), int(spp), float(tv), float(tj), float(err)))

fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
for res, marker in [(128, "o"), (512, "s")]:
    r = [x for x in rows if x[0] == res]
    ax.plot([x[2] for x in r], [x[4] for x in r], marker=marker, label=f"{res}² value")
    ax.plot([x[3] for x in r], [x[4] for x in r], marker=marker, linestyle="--", label=f"{res}² value + Jacobian")
    for x in r:
        ax.annotate(f"{x[1]} spp", (x[2], x[4]), textcoords="offset points", xytext=(4, 4), fontsize=8)
ax.set_xscale("log")
ax.set_xlabel("render time (ms, 2 cores)")
ax.set_ylabel("relative RMSE vs 256 spp")
ax.set_title("fabricfit renderer: speed versus error (default cylinder scene)")
ax.grid(True, which="both", alpha=0.3)
ax.legend(fontsize=8)
out = pathlib.Path(os.environ.get("IMAGES", root / "docs/images")) / "render-speed-vs-error.png"
fig.tight_layout()
fig.savefig(out)
print(out)
