"""Shared helpers of the evaluation scripts (scripts/fit-results.py, scripts/report.py):
reading parameter files, per-parameter errors against a known answer, percentiles, and
Markdown sections of docs/results.md. Standard library only."""
import json
import math
import os
import re

# Table 2 of Jin et al. (SIGGRAPH Asia 2022): the span each error is normalised by.
# Densities are compared in log space, over ln(335/45).
SPANS = {
    "density": math.log(335 / 45), "roughness": 0.99, "diffuse": 1.0, "specular": 1.0,
    "heightfield_scale": 1.9, "diffuse_blend": 1.0, "noise_level": 10.0,
}
QUANTITIES = ["density", "roughness", "diffuse", "specular", "heightfield_scale",
              "diffuse_blend", "noise_level"]
UNITS = {"density": "%", "roughness": "α", "diffuse": "albedo", "specular": "albedo",
         "heightfield_scale": "β", "diffuse_blend": "w", "noise_level": "Q"}


def load(path):
    with open(path) as f:
        return json.load(f)


def flat(p):
    out = {}
    for y in ("warp", "weft"):
        for k in ("density", "roughness", "heightfield_scale"):
            out[f"{y}.{k}"] = p[y][k]
        for k in ("diffuse", "specular"):
            for c in range(3):
                out[f"{y}.{k}[{c}]"] = p[y][k][c]
    out["diffuse_blend"] = p["diffuse_blend"]
    out["noise_level"] = p["noise_level"]
    return out


def quantity(key):
    q = key.split(".", 1)[-1]
    if q.startswith("diffuse["):
        return "diffuse"
    if q.startswith("specular"):
        return "specular"
    return q


def errors(truth, fitted):
    """Per quantity (warp and weft pooled, colour channels pooled): the absolute errors in
    natural units (densities in percent), and the mean error normalised by Table 2's spans."""
    ft, ff = flat(truth), flat(fitted)
    errs, normalised = {}, []
    for k in ft:
        q = quantity(k)
        if q == "density":
            e = abs(ff[k] / ft[k] - 1) * 100
            normalised.append(abs(math.log(ff[k] / ft[k])) / SPANS[q])
        else:
            e = abs(ff[k] - ft[k])
            normalised.append(e / SPANS[q])
        errs.setdefault(q, []).append(e)
    return errs, sum(normalised) / len(normalised)


def pct(xs, q):
    xs = sorted(x for x in xs if x is not None and not math.isnan(x))
    if not xs:
        return float("nan")
    k = (len(xs) - 1) * q
    lo = int(k)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def median(xs):
    return pct(xs, 0.5)


def replace_section(path, name, body):
    """Replace (or append) the part of a Markdown file between <!-- name:start --> and
    <!-- name:end -->."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    new = f"{start}\n{body.strip()}\n{end}"
    text = open(path).read() if os.path.exists(path) else "# Measured results\n"
    if start in text:
        text = re.sub(re.escape(start) + ".*?" + re.escape(end), lambda m: new, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + new + "\n"
    with open(path, "w") as f:
        f.write(text)
