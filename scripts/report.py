#!/usr/bin/env python3
"""The experiments of the evaluation report (docs/results.md), each resumable: rerun after an
interruption and finished fits are kept. Called by scripts/report.sh, which builds the binary,
prepares WORK (a copy of the binary in WORK/fabricfit, the held-out set of
scripts/eval-fit.sh in WORK/eval-fit) and a Python with matplotlib, numpy and Pillow.

    scripts/report.py WORK RESULTS_MD IMAGES_DIR [--quick] [--real DIR] STEP...

Steps: pareto, hard, sweep, plane, rotation, degrade, scaling, real. Each writes its section
of RESULTS_MD (between <!-- report-STEP:start/end --> markers) and its plots in IMAGES_DIR.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fitlib import QUANTITIES, errors, load, median, pct, replace_section  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATTERNS = ["plain", "twill", "twill-90", "satin", "satin-90"]


def machine():
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {cpu}"


class Ctx:
    def __init__(self, args):
        self.work = os.path.abspath(args.work)
        self.results = args.results
        self.images = args.images
        self.quick = args.quick
        self.real = args.real
        self.bin = os.path.join(self.work, "fabricfit")
        self.eval_dir = os.path.join(self.work, "eval-fit")
        os.makedirs(self.images, exist_ok=True)

    def n(self, full, quick):
        return quick if self.quick else full

    def header(self, step, seconds, extra="", log=None):
        """Where, when and how a section was measured. With a log, the cost is the fits'
        own wall time summed (a resumed step's elapsed time would understate it)."""
        mode = " --quick" if self.quick else ""
        if log is not None:
            rows = list(log.rows.values())
            seconds = sum(r.get("wall_s", 0) for r in rows)
            cost = f"{len(rows)} fits, {seconds / 60:.1f} min of fitting"
        elif seconds is not None:
            cost = f"{seconds / 60:.1f} min"
        return (f"Measured {time.strftime('%Y-%m-%d', time.gmtime())} on {machine()} with "
                f"`scripts/report.sh{mode}` (step `{step}`" + (f": {cost}" if log is not None or seconds is not None else "")
                + f"){extra}.")

    def image(self, name):
        return os.path.join(self.images, name)

    def image_link(self, name):
        rel = os.path.relpath(self.image(name), os.path.dirname(os.path.abspath(self.results)))
        return f"![{name}]({rel})"


# ---------------------------------------------------------------- running the binary

def run_measured(cmd, env=None):
    """Run a command and measure its wall time and peak resident memory (MiB)."""
    t = time.time()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    out = p.stdout.read()
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.time() - t
    if p.returncode != 0:
        msg = err.decode(errors="replace").strip().splitlines()[-1:]
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed: {msg}")
    return out.decode(), wall, usage.ru_maxrss / 1024


def render(ctx, params, photo, size=3072, spp=16, seed=0, scene=None):
    if os.path.exists(photo):
        return
    os.makedirs(os.path.dirname(photo), exist_ok=True)
    cmd = [ctx.bin, "render", params, "--size", f"{size}x{size}", "--spp", str(spp),
           "--seed", str(seed), "-o", photo, "--quiet"]
    if scene:
        cmd += ["--scene", scene]
    run_measured(cmd)


class Log:
    """One JSON record per finished case, keyed, appended as each finishes."""

    def __init__(self, path):
        self.path = path
        self.rows = {}
        if os.path.exists(path):
            for line in open(path):
                if line.strip():
                    r = json.loads(line)
                    self.rows[r["key"]] = r

    def has(self, key):
        """Finished; a failed case is tried again on the next run."""
        return key in self.rows and not self.rows[key].get("failed")

    def add(self, rec):
        self.rows[rec["key"]] = rec
        with open(self.path, "a") as f:
            f.write(json.dumps(rec) + "\n")

    def where(self, **kw):
        return [r for r in self.rows.values() if all(r.get(k) == v for k, v in kw.items())]


def open_step(ctx, name):
    """A step's start time, folder and fit log."""
    work = os.path.join(ctx.work, name)
    os.makedirs(work, exist_ok=True)
    return time.time(), work, Log(os.path.join(work, "fits.jsonl"))


def fit_case(ctx, log, key, photo, truth, flags=(), scene=None, env=None, **tags):
    """Fit one photo (unless the log has it) and record errors, quality and cost."""
    if log.has(key):
        return log.rows[key]
    out = os.path.join(os.path.dirname(log.path), "fits", key)
    if os.path.exists(out):
        shutil.rmtree(out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    cmd = [ctx.bin, "fit", photo, "-o", out, "--truth", truth, "--json", "--quiet", *flags]
    if scene:
        cmd += ["--scene", scene]
    rec = {"key": key, "photo": photo, "truth": truth, "flags": list(flags), **tags}
    try:
        stdout, wall, rss = run_measured(cmd, env)
    except RuntimeError as e:
        rec.update(failed=True, error=str(e))
        log.add(rec)
        return rec
    report = json.loads(stdout.strip().splitlines()[-1])
    fitted = load(os.path.join(report["output"], "params.json"))
    t = load(truth)
    errs, norm = errors(t, fitted)
    rec.update(
        failed=False, wall_s=wall, rss_mib=rss, seconds=report["timings"]["total_s"],
        pattern_true=t["pattern"], pattern_fit=fitted["pattern"],
        pattern_ok=t["pattern"] == fitted["pattern"], errs=errs, normalised=norm,
        quality=report["quality"], rotation=report.get("rotation"),
        held=[h["name"] for h in report["held"] if h["reason"] != "given"],
        evaluations=sum(c["evaluations"] for c in report["candidates"]),
        novel=(report.get("truth") or {}).get("novel_view", {}).get("relative_rms", float("nan")),
        verdict=(report.get("truth") or {}).get("verdict"),
    )
    log.add(rec)
    print(f"report: {key}: {rec['pattern_fit']} ({'ok' if rec['pattern_ok'] else 'wrong'}), "
          f"error {norm:.3f}, {wall:.1f} s", flush=True)
    return rec


def eval_photo(ctx, i):
    ext = "jpg" if i % 4 == 3 else "png"
    return os.path.join(ctx.eval_dir, "photos", f"{i:04d}.{ext}")


def eval_truth(ctx, i):
    return os.path.join(ctx.eval_dir, "set", "samples", f"{i // 1000:05d}", f"{i:08d}.json")


def png_indices(ctx, count):
    """The first `count` held-out photos saved as PNG (a quarter of the set is JPEG)."""
    return [i for i in range(4 * count) if i % 4 != 3][:count]


def summary(rows):
    ok = [r for r in rows if not r.get("failed")]
    def med(f):
        return median([f(r) for r in ok]) if ok else float("nan")
    def err(q, p=0.5):
        return pct([e for r in ok for e in r["errs"][q]], p)
    return {
        "n": len(rows), "failed": len(rows) - len(ok),
        "pattern": sum(r["pattern_ok"] for r in ok) / max(len(rows), 1),
        "seconds": med(lambda r: r["wall_s"]), "rss": med(lambda r: r["rss_mib"]),
        "fit_seconds": med(lambda r: r.get("seconds", float("nan"))),
        "normalised": med(lambda r: r["normalised"]),
        "novel": med(lambda r: r.get("novel", float("nan"))),
        "verdicts": {v: sum(r.get("verdict") == v for r in ok) for v in ("agree", "search", "objective")},
        "ssim_whole": med(lambda r: r["quality"]["ssim_whole"]),
        "ssim_crop": med(lambda r: r["quality"]["ssim_crop"]),
        "poor": sum(bool(r["quality"]["poor"]) for r in ok),
        "err": {q: err(q) for q in QUANTITIES},
        "err90": {q: err(q, 0.9) for q in QUANTITIES},
    }


def fmt(x, spec=".3f"):
    return "–" if x != x else format(x, spec)


def plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as p
    return p


ERROR_NOTE = ("Parameter error: for each fit, the mean over the 21 continuous parameters and Q "
              "of the absolute error divided by Table 2's span (densities as |ln(fit/true)| over "
              "ln(335/45)); the table gives the median over fits. 0 is exact; a fit that "
              "guesses the middle of every range scores about 0.25.")


# ---------------------------------------------------------------- pareto

def step_pareto(ctx):
    """Budgets and iteration counts against parameter error and time."""
    t0, work, log = open_step(ctx, "pareto")
    configs = [
        ("FabricNet alone (--no-refine)", ["--no-refine"]),
        ("--budget fast", ["--budget", "fast"]),
        ("default, 2 iterations", ["--iterations", "2"]),
        ("default, 5 iterations", ["--iterations", "5"]),
        ("default, 10 iterations", ["--iterations", "10"]),
        ("--budget default (20 iterations)", []),
        ("--budget best", ["--budget", "best"]),
        ("--no-net", ["--no-net"]),
        ("--method lbfgs", ["--method", "lbfgs"]),
    ]
    photos = list(range(ctx.n(5, 1)))
    for i in photos:
        for name, flags in configs:
            fit_case(ctx, log, f"{i:04d}-{name}", eval_photo(ctx, i), eval_truth(ctx, i), flags,
                     config=name)
    rows = []
    for name, _ in configs:
        rows.append((name, summary(log.where(config=name))))
    lines = ["| setting | photos | median s/command | median s/fit | pattern accuracy | parameter error | novel-view error | agree / search / objective | density (%) | roughness | diffuse | median SSIM whole | median SSIM crop |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in rows:
        v = s["verdicts"]
        lines.append(f"| {name} | {s['n']} | {s['seconds']:.1f} | {s['fit_seconds']:.1f} | {100 * s['pattern']:.0f} % | "
                     f"{fmt(s['normalised'])} | {fmt(100 * s['novel'], '.1f')} % | "
                     f"{v['agree']} / {v['search']} / {v['objective']} | {fmt(s['err']['density'], '.2f')} | "
                     f"{fmt(s['err']['roughness'])} | {fmt(s['err']['diffuse'])} | "
                     f"{fmt(s['ssim_whole'])} | {fmt(s['ssim_crop'])} |")
    p = plt()
    fig, axes = p.subplots(1, 3, figsize=(16, 4.2), dpi=110)
    pts = [(s["seconds"], s["normalised"], 1 - s["ssim_whole"], s["novel"], name) for name, s in rows]
    for ax, k, label in [(axes[0], 1, "parameter error (median, normalised)"),
                         (axes[1], 3, "novel-view error (median relative RMS)"),
                         (axes[2], 2, "1 − SSIM of the whole view (median)")]:
        for x in pts:
            colour = "tab:red" if "no-net" in x[-1] else "tab:green" if "lbfgs" in x[-1] else "tab:blue"
            ax.scatter(x[0], x[k], color=colour)
            ax.annotate(x[-1], (x[0], x[k]), textcoords="offset points", xytext=(4, 3), fontsize=7)
        # The Pareto front: no other setting is both faster and better.
        front = sorted((x for x in pts if not any(y[0] <= x[0] and y[k] < x[k] and y != x
                                                  for y in pts)), key=lambda x: x[0])
        ax.plot([x[0] for x in front], [x[k] for x in front], "--", color="gray", lw=1)
        ax.set_xscale("log")
        ticks = [t for t in (5, 8, 10, 15, 20, 30, 45, 60, 90, 120)
                 if min(x[0] for x in pts) / 1.3 <= t <= max(x[0] for x in pts) * 1.3]
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("median wall seconds per `fabricfit fit` (3072² photo, 2 cores)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("fabricfit fit: time against error (dashed: Pareto front)")
    fig.tight_layout()
    fig.savefig(ctx.image("fit-pareto.png"))
    body = f"""## Fit: time against error (Pareto)

{ctx.header("pareto", time.time() - t0, log=log)} The same {len(photos)} held-out photos (seed 5005,
3072², 16 spp) fitted with each setting, one fit at a time, each with `--truth` (the
novel-view error and the verdict of report.json's truth check). "s/command" is the wall time of
the whole `fabricfit fit` command (decoding the 3072² photo and writing the 3072² render and
comparison images included, about 3 s); "s/fit" is the report's own `timings.total_s`
(registration to the quality measures), the figure the other tables use. {ERROR_NOTE}

{chr(10).join(lines)}

{ctx.image_link("fit-pareto.png")}
"""
    replace_section(ctx.results, "report-pareto", body)


# ---------------------------------------------------------------- hard cases

HARD = [
    ("roughness ≈ 0.01", {"roughness": {"uniform_squared": [0.1, 0.12]}}),
    ("roughness ≈ 1", {"roughness": {"uniform_squared": [0.95, 1.0]}}),
    ("45 yarns/inch", {"density": {"uniform": [45, 48]}}),
    ("335 yarns/inch", {"density": {"uniform": [320, 335]}}),
    ("β ≈ 0.1", {"heightfield_scale": {"uniform": [0.1, 0.15]}}),
    ("β ≈ 2", {"heightfield_scale": {"uniform": [1.9, 2.0]}}),
    ("Q = 10", {"noise_levels": [10]}),
    ("contrasting warp and weft", {}),
    ("nearly black", {"diffuse": {"uniform": [0.0, 0.04]}}),
    ("nearly white", {"diffuse": {"uniform": [0.92, 1.0]}, "specular_exponent": {"uniform": [0.0, 0.3]}}),
]


def contrast(params_path, k):
    """Warp and weft of opposite saturated colours (the sampler draws them alike)."""
    p = load(params_path)
    pairs = [([0.85, 0.08, 0.05], [0.04, 0.15, 0.8]), ([0.9, 0.85, 0.1], [0.3, 0.02, 0.5]),
             ([0.05, 0.6, 0.1], [0.8, 0.1, 0.5]), ([0.95, 0.95, 0.95], [0.02, 0.02, 0.02])]
    a, b = pairs[k % len(pairs)]
    for y, c in (("warp", a), ("weft", b)):
        p[y]["diffuse"] = c
        p[y]["specular"] = [min(1.0, x ** 0.5) for x in c]
    with open(params_path, "w") as f:
        json.dump(p, f, indent=2)


def ordinary_rows(ctx):
    """The default fits of the held-out set (scripts/eval-fit.sh's default.jsonl), as records
    like fit_case's."""
    rows = []
    path = os.path.join(ctx.eval_dir, "default.jsonl")
    for line in open(path) if os.path.exists(path) else []:
        if not line.strip():
            continue
        r = json.loads(line)
        i = int(os.path.basename(r["photo"]).split(".")[0])
        t, f = load(eval_truth(ctx, i)), load(os.path.join(r["output"], "params.json"))
        errs, norm = errors(t, f)
        rows.append({"failed": False, "wall_s": r["timings"]["total_s"], "rss_mib": float("nan"),
                     "pattern_ok": t["pattern"] == f["pattern"], "errs": errs,
                     "normalised": norm, "quality": r["quality"]})
    return rows


def failure(r):
    """A fit a user would have to redo: failed, flagged poor, wrong pattern, or a density off
    by more than 10 %."""
    if r.get("failed"):
        return True
    return (bool(r["quality"]["poor"]) or not r["pattern_ok"]
            or max(r["errs"]["density"]) > 10.0)


def step_hard(ctx):
    t0, work, log = open_step(ctx, "hard")
    per = ctx.n(4, 1)
    for ci, (name, sampler) in enumerate(HARD):
        d = os.path.join(work, f"case{ci:02d}")
        if not os.path.exists(os.path.join(d, "dataset.json")):
            sp = os.path.join(work, f"case{ci:02d}.sampler.json")
            with open(sp, "w") as f:
                json.dump(sampler, f)
            run_measured([ctx.bin, "generate", d, "--count", str(per), "--seed", str(7000 + ci),
                          "--sampler", sp, "--quiet"])
            if name.startswith("contrasting"):
                for k in range(per):
                    contrast(os.path.join(d, "samples", "00000", f"{k:08d}.json"), k)
        for k in range(per):
            truth = os.path.join(d, "samples", "00000", f"{k:08d}.json")
            photo = os.path.join(d, "photos", f"{k:04d}.png")
            render(ctx, truth, photo, seed=100 * ci + k)
            fit_case(ctx, log, f"case{ci:02d}-{k}", photo, truth, case=name)
    ordinary = ordinary_rows(ctx)
    lines = ["| set | fits | failure rate | pattern accuracy | parameter error | density (%) | roughness | diffuse | specular | median SSIM whole | flagged poor |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    def row(name, rows):
        s = summary(rows)
        fails = sum(failure(r) for r in rows)
        return (f"| {name} | {s['n']} | {100 * fails / max(s['n'], 1):.0f} % | "
                f"{100 * s['pattern']:.0f} % | {fmt(s['normalised'])} | "
                f"{fmt(s['err']['density'], '.2f')} | {fmt(s['err']['roughness'])} | "
                f"{fmt(s['err']['diffuse'])} | {fmt(s['err']['specular'])} | "
                f"{fmt(s['ssim_whole'])} | {s['poor']} |")
    lines += [row(name, log.where(case=name)) for name, _ in HARD]
    lines.append(row("**all hard cases**", [r for r in log.rows.values() if "case" in r]))
    lines.append(row("ordinary (held-out set)", ordinary))
    body = f"""## Fit: hard cases

{ctx.header("hard", time.time() - t0, log=log)} {per} fabrics per case, drawn by `fabricfit generate
--sampler` with the case's distribution narrowed to the edge of Table 2 (everything else as
Table 2), rendered at 3072², 16 spp, fitted with the default settings; the ordinary set is
the default fits of the held-out set (seed 5005, the `eval` step). Contrasting warp and weft: drawn as Table 2,
then the two yarns' diffuse colours set to opposite saturated colours (red/blue,
yellow/purple, green/pink, white/black) with k_s = k_d^0.5. A failure is a fit a user would
redo: the command failed, the fit is flagged poor, the pattern is wrong, or a density is off
by more than 10 %. {ERROR_NOTE}

{chr(10).join(lines)}
"""
    replace_section(ctx.results, "report-hard", body)


# ---------------------------------------------------------------- finiteness sweep

def step_sweep(ctx):
    t0 = time.time()
    trials = ctx.n(5000, 300)
    exe = os.path.join(ROOT, "target", "release", "examples", "sweep_finite")
    out, wall, _ = run_measured([exe, str(trials)])
    r = json.loads(out)
    # The fits of the hard cases and of every other step: every parameter finite.
    fits, bad = 0, 0
    for dirpath, _, files in os.walk(ctx.work):
        if "params.json" in files and "fits" in dirpath:
            fits += 1
            text = open(os.path.join(dirpath, "params.json")).read()
            bad += any(w in text for w in ("NaN", "nan", "inf", "null"))
    body = f"""## Numerics: the renderer and its Jacobian over the whole accepted domain

{ctx.header("sweep", time.time() - t0)} `target/release/examples/sweep_finite {trials}`
(`crates/fabric-model/examples/sweep_finite.rs`): {trials} parameter sets from
`fabric_model::domain::DomainSampler` (every continuous parameter at its lower bound a quarter
of the time, at its upper bound a quarter, uniform inside otherwise, over the accepted
ranges of docs/params.md, not only Table 2's: roughness 0.001–1, density 5–1000/inch,
β 0–10, optical thickness 0–1000; noise level 10 on half the sets; a flat warp with zero
optical thickness on a third), each rendered with values and all 22 derivatives in f32 and in
f64, under the cylinder and the plane scene, over the whole view and over a window on the
cylinder's grazing limb (16² pixels, 2 spp each).

| cases tried | pixels (f32 + f64) | non-finite values | negative values | non-finite derivatives |
|---|---|---|---|---|
| {r['cases']} | {r['pixels']} | {r['non_finite_values']} | {r['negative_values']} | {r['non_finite_derivatives']} |

Every fit written by this report ({fits} `params.json` files) was checked for non-finite
numbers: {bad} had any. The same sampler, at 60 sets, is the test
`render::tests::finite_over_the_whole_parameter_domain`.
"""
    replace_section(ctx.results, "report-sweep", body)


# ---------------------------------------------------------------- cylinder against plane

def step_plane(ctx):
    t0, work, log = open_step(ctx, "plane")
    scenes = {"cylinder": os.path.join(ROOT, "assets/scenes/cylinder.json"),
              "plane": os.path.join(ROOT, "assets/scenes/plane.json")}
    n = ctx.n(6, 1)
    for i in range(n):
        truth = eval_truth(ctx, i)
        for sname, spath in scenes.items():
            photo = os.path.join(work, sname, f"{i:04d}.png")
            render(ctx, truth, photo, seed=i, scene=spath)
            fit_case(ctx, log, f"{sname}-nonet-{i}", photo, truth, ["--no-net"], scene=spath,
                     scene_name=sname, start="no-net", index=i)
            if sname == "cylinder":
                fit_case(ctx, log, f"{sname}-net-{i}", photo, truth, [], scene=spath,
                         scene_name=sname, start="net", index=i)
    lines = ["| fabric | truth | cylinder: SSIM whole / crop | plane: SSIM whole / crop | cylinder: parameter error | plane: parameter error | cylinder + FabricNet: SSIM whole / error |",
             "|---|---|---|---|---|---|---|"]
    for i in range(n):
        c = log.rows.get(f"cylinder-nonet-{i}")
        pl = log.rows.get(f"plane-nonet-{i}")
        cn = log.rows.get(f"cylinder-net-{i}")
        if not (c and pl and cn) or c.get("failed") or pl.get("failed") or cn.get("failed"):
            continue
        lines.append(f"| {i} | {c['pattern_true']} | {c['quality']['ssim_whole']:.2f} / {c['quality']['ssim_crop']:.2f} | "
                     f"{pl['quality']['ssim_whole']:.2f} / {pl['quality']['ssim_crop']:.2f} | "
                     f"{c['normalised']:.3f} | {pl['normalised']:.3f} | "
                     f"{cn['quality']['ssim_whole']:.2f} / {cn['normalised']:.3f} |")
    sc = summary(log.where(scene_name="cylinder", start="no-net"))
    sp = summary(log.where(scene_name="plane", start="no-net"))
    sn = summary(log.where(scene_name="cylinder", start="net"))
    tab = ["| capture | fits | pattern | parameter error | density (%) | roughness | specular | β | median SSIM whole | median SSIM crop |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for label, s in [("cylinder, --no-net", sc), ("plane, --no-net", sp), ("cylinder, FabricNet + refinement", sn)]:
        tab.append(f"| {label} | {s['n']} | {100 * s['pattern']:.0f} % | {fmt(s['normalised'])} | "
                   f"{fmt(s['err']['density'], '.2f')} | {fmt(s['err']['roughness'])} | "
                   f"{fmt(s['err']['specular'])} | {fmt(s['err']['heightfield_scale'])} | "
                   f"{fmt(s['ssim_whole'])} | {fmt(s['ssim_crop'])} |")
    body = f"""## Ablation: the cylinder against a flat sample

{ctx.header("plane", time.time() - t0, log=log)} The paper (Jin et al. 2022, Sec. 6) reports SSIM
0.68 / 0.68 / 0.66 for three fabrics captured on the cylinder against 0.24 / 0.26 / 0.37 on a
flat plane. Here the first {n} fabrics of the held-out set are rendered (3072², 16 spp) with
both bundled scenes, `assets/scenes/cylinder.json` and `assets/scenes/plane.json` (same
camera, flash and fabric), and fitted with that scene. Both are fitted with `--no-net`,
because FabricNet was trained on the cylinder only (with the plane scene the fit drops it by
itself); the last column is the default fit on the cylinder. SSIM here is of our fit against
the photo it was fitted to, at 768² (whole) and 256² (centre crop). {ERROR_NOTE}

{chr(10).join(tab)}

{chr(10).join(lines)}
"""
    replace_section(ctx.results, "report-plane", body)


# ---------------------------------------------------------------- rotation

def step_rotation(ctx):
    t0, work, log = open_step(ctx, "rotation")
    base = load(os.path.join(ROOT, "assets/scenes/cylinder.json"))
    angles = [0, 5, 10, 20, 30, 45] if not ctx.quick else [0, 45]
    n = ctx.n(3, 1)
    for a in angles:
        scene = os.path.join(work, f"cylinder-{a}.json")
        if not os.path.exists(scene):
            s = json.loads(json.dumps(base))
            s["surface"]["rotation_deg"] = float(a)
            with open(scene, "w") as f:
                json.dump(s, f, indent=2)
        for i in range(n):
            truth = eval_truth(ctx, i)
            photo = os.path.join(work, f"{a:02d}", f"{i:04d}.png")
            render(ctx, truth, photo, seed=i, scene=scene)
            for mode, flags in [("estimated", []), ("assumed 0°", ["--rotation", "0"])]:
                fit_case(ctx, log, f"{a:02d}-{mode}-{i}", photo, truth, flags, angle=a, mode=mode)
    lines = ["| rotation | rotation estimate: pattern / parameter error / SSIM whole / estimated ° | assumed 0°: pattern / parameter error / SSIM whole |",
             "|---|---|---|"]
    curves = {}
    for a in angles:
        cells = []
        for mode in ["estimated", "assumed 0°"]:
            rows = log.where(angle=a, mode=mode)
            s = summary(rows)
            curves.setdefault(mode, []).append((a, s["normalised"], s["ssim_whole"]))
            cell = f"{100 * s['pattern']:.0f} % / {fmt(s['normalised'])} / {fmt(s['ssim_whole'])}"
            if mode == "estimated":
                est = [r["rotation"]["estimated_deg"] if r["rotation"]["applied"] else 0.0
                       for r in rows if not r.get("failed") and r.get("rotation")]
                cell += " / " + ", ".join(f"{e:.1f}" for e in est)
            cells.append(cell)
        lines.append(f"| {a}° | {cells[0]} | {cells[1]} |")
    p = plt()
    fig, axes = p.subplots(1, 2, figsize=(10, 3.8), dpi=110)
    for mode, pts in curves.items():
        axes[0].plot([x[0] for x in pts], [x[1] for x in pts], "o-", label=mode)
        axes[1].plot([x[0] for x in pts], [x[2] for x in pts], "o-", label=mode)
    axes[0].set_ylabel("parameter error (median, normalised)")
    axes[1].set_ylabel("SSIM of the whole view (median)")
    axes[0].set_ylim(0, 0.4)
    axes[1].set_ylim(0, 1)
    for ax in axes:
        ax.set_xlabel("in-plane rotation of the sample on the cylinder (°)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("fit against the sample's rotation, with and without the rotation estimate")
    fig.tight_layout()
    fig.savefig(ctx.image("fit-rotation.png"))
    body = f"""## Ablation: the sample's in-plane rotation

{ctx.header("rotation", time.time() - t0, log=log)} The paper's supplementary Fig. 10 shows its fit
degrading as the fabric turns on the cylinder from 0° to 45°. Here the first {n} held-out
fabrics are rendered on the cylinder with the sample turned by each angle (the scene's
`rotation_deg`), and fitted with the default scene either with the rotation estimated from the
photo's spectrum (the default) or with `--rotation 0` (the sample assumed straight, as the
paper does). The estimate is in (−45°, 45°]: at 45° a weave and its 90° turn are one lattice,
so the estimate may come back as −45°. {ERROR_NOTE}

{chr(10).join(lines)}

{ctx.image_link("fit-rotation.png")}
"""
    replace_section(ctx.results, "report-rotation", body)


# ---------------------------------------------------------------- degradations

DEGRADATIONS = [
    ("sensor noise (σ, 8-bit units)", "noise", [2, 5, 10]),
    ("JPEG quality", "jpeg", [90, 70, 40]),
    ("defocus blur (σ, px at 3072²)", "blur", [1, 2, 4]),
    ("exposure (stops)", "exposure", [-1.0, -0.5, 0.5]),
    ("white balance (R and B gain, B = 1/R)", "white", [1.1, 1.2, 1.35]),
    ("camera roll (°)", "roll", [1, 3, 5]),
]


def srgb_to_linear(x):
    import numpy as np
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x):
    import numpy as np
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def degrade(src, dst, kind, strength, seed):
    import numpy as np
    from PIL import Image, ImageFilter
    if os.path.exists(dst):
        return
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    img = Image.open(src).convert("RGB")
    tmp = dst + ".tmp" + os.path.splitext(dst)[1]
    if kind == "jpeg":
        img.save(tmp, quality=int(strength))
    elif kind == "blur":
        img.filter(ImageFilter.GaussianBlur(strength)).save(tmp)
    elif kind == "roll":
        img.rotate(strength, resample=Image.BICUBIC).save(tmp)
    else:
        x = np.asarray(img).astype(np.float64) / 255
        if kind == "noise":
            rng = np.random.default_rng(seed)
            x = np.clip(x + rng.normal(0, strength / 255, x.shape), 0, 1)
        else:
            lin = srgb_to_linear(x)
            if kind == "exposure":
                lin = lin * 2.0 ** strength
            else:
                lin = lin * np.array([strength, 1.0, 1.0 / strength])
            x = linear_to_srgb(lin)
        Image.fromarray((x * 255 + 0.5).astype(np.uint8)).save(tmp)
    os.replace(tmp, dst)


def step_degrade(ctx):
    t0, work, log = open_step(ctx, "degrade")
    idx = png_indices(ctx, ctx.n(4, 1))
    for i in idx:
        fit_case(ctx, log, f"clean-{i}", eval_photo(ctx, i), eval_truth(ctx, i), kind="clean",
                 strength=0)
    for label, kind, strengths in DEGRADATIONS:
        for s in (strengths if not ctx.quick else strengths[-1:]):
            for i in idx:
                ext = "jpg" if kind == "jpeg" else "png"
                photo = os.path.join(work, kind, f"{s}", f"{i:04d}.{ext}")
                degrade(eval_photo(ctx, i), photo, kind, s, seed=i)
                fit_case(ctx, log, f"{kind}-{s}-{i}", photo, eval_truth(ctx, i), kind=kind,
                         strength=s)
    clean = summary(log.where(kind="clean"))
    lines = ["| degradation | strength | pattern | parameter error | density (%) | roughness | diffuse | median SSIM whole | flagged poor |",
             "|---|---|---|---|---|---|---|---|---|",
             f"| none | – | {100 * clean['pattern']:.0f} % | {fmt(clean['normalised'])} | "
             f"{fmt(clean['err']['density'], '.2f')} | {fmt(clean['err']['roughness'])} | "
             f"{fmt(clean['err']['diffuse'])} | {fmt(clean['ssim_whole'])} | {clean['poor']} |"]
    p = plt()
    fig, axes = p.subplots(2, 3, figsize=(12, 6.5), dpi=100)
    for ax, (label, kind, strengths) in zip(axes.flat, DEGRADATIONS):
        xs, ys, ds = [0 if kind not in ("jpeg", "white") else (100 if kind == "jpeg" else 1.0)], [clean["normalised"]], [clean["err"]["density"]]
        for st in (strengths if not ctx.quick else strengths[-1:]):
            s = summary(log.where(kind=kind, strength=st))
            lines.append(f"| {label} | {st} | {100 * s['pattern']:.0f} % | {fmt(s['normalised'])} | "
                         f"{fmt(s['err']['density'], '.2f')} | {fmt(s['err']['roughness'])} | "
                         f"{fmt(s['err']['diffuse'])} | {fmt(s['ssim_whole'])} | {s['poor']} |")
            xs.append(st)
            ys.append(s["normalised"])
            ds.append(s["err"]["density"])
        order = sorted(range(len(xs)), key=lambda k: xs[k])
        ax.plot([xs[k] for k in order], [ys[k] for k in order], "o-", label="parameter error")
        ax2 = ax.twinx()
        ax2.plot([xs[k] for k in order], [ds[k] for k in order], "s--", color="tab:orange",
                 label="density error (%)")
        ax2.set_ylabel("median density error (%)", fontsize=8, color="tab:orange")
        # From zero: with a few photos per point, small wiggles are noise, not trends.
        ax.set_ylim(0, 1.15 * max(y for y in ys if y == y))
        ax2.set_ylim(0, 1.15 * max(max(d for d in ds if d == d), 1.0))
        ax.set_title(label, fontsize=9)
        ax.set_ylabel("parameter error", fontsize=8)
        ax.grid(True, alpha=0.3)
        if kind == "jpeg":
            ax.invert_xaxis()
    fig.suptitle("fit error against each degradation's strength (the clean photo: 0 / quality 100 / gain 1)")
    fig.tight_layout()
    fig.savefig(ctx.image("fit-degradations.png"))
    body = f"""## Fit: robustness to a real camera

{ctx.header("degrade", time.time() - t0, log=log)} The first {len(idx)} held-out PNG photos (3072²,
16 spp), each degraded one way at a time at three strengths, then fitted with the default
settings. Noise is Gaussian on the 8-bit display values; JPEG is Pillow's encoder; blur is
a Gaussian; exposure and white balance scale the linear values (white balance: red × g,
blue × 1/g); roll turns the whole photo about its centre (the camera turned, which the
registration's roll absorbs). {ERROR_NOTE}

{chr(10).join(lines)}

{ctx.image_link("fit-degradations.png")}
"""
    replace_section(ctx.results, "report-degrade", body)


# ---------------------------------------------------------------- scaling

HOLD_ORDER = [
    "optical_thickness", "diffuse_blend", "weft.specular[0]", "weft.specular[1]",
    "weft.specular[2]", "warp.specular[0]", "warp.specular[1]", "warp.specular[2]",
    "weft.heightfield_scale", "warp.heightfield_scale", "weft.roughness", "warp.roughness",
    "weft.diffuse[0]", "weft.diffuse[1]", "weft.diffuse[2]", "warp.diffuse[0]",
    "warp.diffuse[1]", "warp.diffuse[2]", "weft.density", "warp.density",
]


def truth_value(t, name):
    if "." not in name:
        return t[name]
    y, k = name.split(".")
    if "[" in k:
        k, c = k[:-1].split("[")
        return t[y][k][int(c)]
    return t[y][k]


def step_scaling(ctx):
    t0, work, log = open_step(ctx, "scaling")
    n = ctx.n(3, 1)
    sizes = [512, 1024, 2048, 3072] if not ctx.quick else [512, 1024]
    for size in sizes:
        for i in range(n):
            truth = eval_truth(ctx, i)
            photo = os.path.join(work, f"{size}", f"{i:04d}.png")
            render(ctx, truth, photo, size=size, seed=i)
            fit_case(ctx, log, f"size-{size}-{i}", photo, truth, size=size)
    holds = [0, 6, 12, 18] if not ctx.quick else [0, 12]
    for k in holds:
        for i in range(n):
            truth = eval_truth(ctx, i)
            t = load(truth)
            flags = []
            for name in HOLD_ORDER[:k]:
                flags += ["--hold", f"{name}={truth_value(t, name)}"]
            fit_case(ctx, log, f"hold-{k}-{i}", eval_photo(ctx, i), truth, flags, held_count=k)
    threads = []
    for nt in [1, 2]:
        env = dict(os.environ, RAYON_NUM_THREADS=str(nt))
        for i in range(ctx.n(2, 1)):
            fit_case(ctx, log, f"threads-{nt}-{i}", eval_photo(ctx, i), eval_truth(ctx, i),
                     env=env, threads=nt)
        count = ctx.n(200, 20)
        cache = os.path.join(work, f"threads-{nt}.json")
        if not os.path.exists(cache):
            # Generation throughput.
            d = os.path.join(work, f"generate-{nt}")
            if os.path.exists(d):
                shutil.rmtree(d)
            _, wall, rss = run_measured([ctx.bin, "generate", d, "--count", str(count), "--seed",
                                         "3", "--quiet"], env)
            shutil.rmtree(d)
            # Training throughput: FabricNet's training step at batch 32 (bench_net.rs).
            exe = os.path.join(ROOT, "target", "release", "examples", "bench_net")
            out, _, _ = run_measured([exe], env)
            step_ms = next((l.split()[1] for l in out.splitlines()
                            if l.startswith("train_step_b32_ms")), "")
            with open(cache, "w") as f:
                json.dump({"rate": count / wall, "rss": rss, "step_ms": step_ms}, f)
        c = load(cache)
        threads.append((nt, c["rate"], c["rss"], f"{c['step_ms']} ms" if c["step_ms"] else ""))
    res = ["| photo side | median s/command | median s/fit | peak memory (MiB) | parameter error | pattern |",
           "|---|---|---|---|---|---|"]
    pts = []
    for size in sizes:
        s = summary(log.where(size=size))
        pts.append((size, s["seconds"], s["rss"]))
        res.append(f"| {size}² | {s['seconds']:.1f} | {s['fit_seconds']:.1f} | {s['rss']:.0f} | {fmt(s['normalised'])} | {100 * s['pattern']:.0f} % |")
    hol = ["| free parameters | held at the truth | median s/command | median s/fit | peak memory (MiB) | evaluations |",
           "|---|---|---|---|---|---|"]
    for k in holds:
        rows = [r for r in log.where(held_count=k) if not r.get("failed")]
        s = summary(rows)
        ev = median([r["evaluations"] for r in rows])
        hol.append(f"| {22 - k} | {k} | {s['seconds']:.1f} | {s['fit_seconds']:.1f} | {s['rss']:.0f} | {ev:.0f} |")
    thr = ["| threads | fit: median s/fit | generation: samples/s | generation: peak MiB | FabricNet training step (batch 32) |",
           "|---|---|---|---|---|"]
    for nt, rate, rss, step in threads:
        s = summary(log.where(threads=nt))
        thr.append(f"| {nt} | {s['fit_seconds']:.1f} | {rate:.1f} | {rss:.0f} | {step or '–'} |")
    p = plt()
    fig, ax = p.subplots(figsize=(6, 3.8), dpi=110)
    ax.plot([x[0] for x in pts], [x[1] for x in pts], "o-", label="seconds per fit")
    ax2 = ax.twinx()
    ax2.plot([x[0] for x in pts], [x[2] for x in pts], "s--", color="tab:orange", label="peak MiB")
    ax.set_xlabel("photo side (pixels)")
    ax.set_ylabel("median seconds per fit")
    ax2.set_ylabel("peak resident memory (MiB)", color="tab:orange")
    ax.grid(True, alpha=0.3)
    ax.set_title("fit cost against photo resolution")
    fig.tight_layout()
    fig.savefig(ctx.image("fit-scaling.png"))
    body = f"""## Scaling

{ctx.header("scaling", time.time() - t0, log=log)} Memory is the peak resident set of the process
(`wait4`'s `ru_maxrss`). {ERROR_NOTE}

Photo resolution (the first {n} held-out fabrics rendered at each side, 16 spp; at 512² and
1024² the densest yarns fall below 2 pixels, so the spectrum loses them):

{chr(10).join(res)}

{ctx.image_link("fit-scaling.png")}

Free parameters (the same photos at 3072², with `--hold NAME=VALUE` fixing parameters at
their true values, in the order optical thickness, blend, specular colours, β, roughness,
diffuse colours, densities; 22 = 21 continuous parameters and the gain):

{chr(10).join(hol)}

Threads (`RAYON_NUM_THREADS`; this machine has {os.cpu_count()} cores): fits of held-out
photos, `fabricfit generate` of {ctx.n(200, 20)} samples, and one FabricNet training step
(forward, backward, AdamW) from `crates/fabric-net/examples/bench_net.rs`:

{chr(10).join(thr)}
"""
    replace_section(ctx.results, "report-scaling", body)


# ---------------------------------------------------------------- real photos

def step_real(ctx):
    if not ctx.real or not os.path.isdir(ctx.real):
        print("report: real: no --real DIR given; the section is left as it is")
        return
    work = os.path.join(ctx.work, "real")
    os.makedirs(work, exist_ok=True)
    scene = os.path.join(ctx.real, "scene.json")
    fitting = 0.0
    lines = ["| photo | size | pattern (start) | SSIM whole (4× down) | SSIM crop | crop, best shift | spectrum corr. | low-freq. rel. RMS | s | densities (/inch) | held by the uncertainty report | least certain (σ / span) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for f in sorted(os.listdir(ctx.real)):
        if not f.lower().endswith((".png", ".jpg", ".jpeg")):
            continue
        name = os.path.splitext(f)[0]
        out = os.path.join(work, name)
        rep = os.path.join(work, name + ".json")
        if not os.path.exists(rep):
            if os.path.exists(out):
                shutil.rmtree(out)
            stdout, wall, rss = run_measured([ctx.bin, "fit", os.path.join(ctx.real, f), "--scene",
                                              scene, "-o", out, "--json", "--quiet"])
            with open(rep, "w") as fh:
                fh.write(stdout.strip().splitlines()[-1])
        r = load(rep)
        fitting += r["timings"]["total_s"]
        q = r["quality"]
        params = load(os.path.join(r["output"], "params.json"))
        held = ", ".join(h["name"] for h in r["held"]) or "none"
        unc = (r.get("uncertainty") or {}).get("params", [])
        top = sorted(unc, key=lambda u: -u["std_error"] / u["span"])[:3]
        least = ", ".join(f"{u['name']} {u['std_error'] / u['span']:.2f}" for u in top) or "–"
        lines.append(f"| {name} | {r['photo_side']}² | {r['pattern']} ({r['start']['source']}) | {q['ssim_whole']:.3f} | "
                     f"{q['ssim_crop']:.3f} | {q['ssim_crop_best_shift']:.3f} | "
                     f"{q['spectrum_correlation']:.3f} | {q['residual_over_contrast']:.3f} | "
                     f"{r['timings']['total_s']:.1f} | {params['warp']['density']:.0f} × {params['weft']['density']:.0f} | {held} | {least} |")
    body = f"""### The fits (numbers only)

{ctx.header("real", fitting, " with `--real` pointing at the photos and their scene")}
Each photo is fitted with the scene it was taken with and the default settings. The photos'
licence does not allow copying them, so neither they nor any image made from them is in the
project.

{chr(10).join(lines)}
"""
    replace_section(ctx.results, "report-real", body)


def step_net_section(ctx):
    """FabricNet: the bundled weights scored on report.sh's fresh test set, and its speed."""
    w = os.path.join(ROOT, "assets", "fabricnet", "default.json")
    tables = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "net-results.py"), w,
                             os.path.join(ctx.work, "net-clean.json"),
                             os.path.join(ctx.work, "net-degraded.json")],
                            check=True, capture_output=True, text=True).stdout
    speed = open(os.path.join(ctx.work, "net-speed.txt")).read().strip()
    clean = load(os.path.join(ctx.work, "net-clean.json"))
    body = f"""### The bundled weights, scored again

{ctx.header("net", None)[:-1]}: `fabricfit train --evaluate` on a freshly generated test set of
{clean['samples']} samples (seed 1001, never trained on), clean and `--degraded`; the training
history is the bundled weights' own metadata (`assets/fabricnet/default.json`, rerun with
`scripts/report.sh --retrain`). Speed: `scripts/bench-net.sh`.

{tables}
`scripts/bench-net.sh` (ms; `RAYON_NUM_THREADS` = 2, then 1):

```text
{speed}
```
"""
    replace_section(ctx.results, "report-net", body)


def step_eval_section(ctx):
    """The tables of scripts/eval-fit.sh (scripts/fit-results.py)."""
    modes = ["default", "no-refine", "fast", "best", "lbfgs", "no-net"]
    tables = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "fit-results.py"),
                             ctx.eval_dir, *modes], check=True, capture_output=True,
                            text=True).stdout
    body = f"""{ctx.header("eval", None)[:-1]} (`scripts/eval-fit.sh`, modes {", ".join(modes)}).

{tables}"""
    replace_section(ctx.results, "report-eval", body)


STEPS = {"net-section": step_net_section, "eval-section": step_eval_section, "pareto": step_pareto, "hard": step_hard, "sweep": step_sweep, "plane": step_plane,
         "rotation": step_rotation, "degrade": step_degrade, "scaling": step_scaling,
         "real": step_real}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("work")
    ap.add_argument("results")
    ap.add_argument("images")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--real")
    ap.add_argument("steps", nargs="+", choices=list(STEPS))
    args = ap.parse_args()
    ctx = Ctx(args)
    for s in args.steps:
        t = time.time()
        print(f"report: step {s}", flush=True)
        STEPS[s](ctx)
        print(f"report: step {s} done in {time.time() - t:.0f} s", flush=True)


if __name__ == "__main__":
    main()
