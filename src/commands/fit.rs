//! `fabricfit fit`: photos in, a folder of results per photo out (params.json, scene.json,
//! render.png, compare.png, report.json), written whole or not at all.

use crate::cli::{BudgetArg, FitArgs, Hold, MethodArg};
use crate::commands::train::bundled_weights_for;
use crate::io;
use crate::results_dir;
use crate::ui;
use anyhow::{bail, Context, Result};
use fabric_data::image_io::encode;
use fabric_fit::fit::Progress as FitProgress;
use fabric_fit::flat::{flat_capture, FlatCapture, FlatScale};
use fabric_model::scene::Encoding;

use fabric_fit::{fit, Budget, FitOptions, FitResult, Method, Photo, Verdict};
use fabric_model::param_table::CONTINUOUS;
use fabric_model::params::PatternSpec;
use fabric_model::{BuiltinPattern, FabricParams, Scene};
use fabric_net::Predictor;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

pub fn run(args: &FitArgs) -> Result<()> {
    let scene = io::read_scene(args.scene.as_deref())?;
    scene.prepare().context("scene")?;
    let truth = match &args.truth {
        Some(p) => Some(io::read_params(p)?),
        None => None,
    };
    let pattern = match &args.pattern {
        Some(p) => Some(read_pattern(p)?),
        None => None,
    };
    let predictor = if args.no_net {
        None
    } else {
        Some(match &args.weights {
            Some(w) => {
                Predictor::load(w).with_context(|| format!("FabricNet weights {}", w.display()))?
            }
            None => bundled_weights_for(
                args.flat || matches!(scene.surface, fabric_model::scene::Surface::Plane { .. }),
            )?,
        })
    };
    let outputs = output_dirs(args)?;
    let given = Given {
        predictor: predictor.as_ref(),
        truth: truth.as_ref(),
        pattern: pattern.as_ref(),
    };
    let jobs = (args.jobs as usize).min(args.photos.len()).max(1);
    if args.photos.len() == 1 {
        return fit_one(args, &scene, &given, &args.photos[0], &outputs[0], true);
    }
    let failed = AtomicUsize::new(0);
    let fit_k = |k: usize| {
        let photo = &args.photos[k];
        if let Err(e) = fit_one(args, &scene, &given, photo, &outputs[k], jobs == 1) {
            ui::print_error(&e.context(photo.display().to_string()));
            failed.fetch_add(1, Ordering::Relaxed);
        }
    };
    side_by_side(args.photos.len(), jobs, &fit_k)?;
    let failed = failed.into_inner();
    if failed > 0 {
        bail!(
            "{failed} of {} photos could not be fitted",
            args.photos.len()
        );
    }
    Ok(())
}

/// Run `work(0..count)` on `jobs` workers, each with its own share of the threads: a fit
/// keeps two threads busy only two-thirds of the time (docs/results.md).
fn side_by_side(count: usize, jobs: usize, work: &(dyn Fn(usize) + Sync)) -> Result<()> {
    let threads = (rayon::current_num_threads() / jobs).max(1);
    let next = AtomicUsize::new(0);
    let pools: Vec<rayon::ThreadPool> = (0..jobs)
        .map(|_| rayon::ThreadPoolBuilder::new().num_threads(threads).build())
        .collect::<std::result::Result<_, _>>()
        .context("cannot start the worker threads")?;
    std::thread::scope(|scope| {
        for pool in &pools {
            let next = &next;
            scope.spawn(move || loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= count {
                    break;
                }
                pool.install(|| work(k));
            });
        }
    });
    Ok(())
}

/// What every photo's fit shares.
struct Given<'a> {
    predictor: Option<&'a Predictor>,
    truth: Option<&'a FabricParams>,
    pattern: Option<&'a PatternSpec>,
}

/// `--pattern`: a built-in name, or a JSON file with {"draft": [[…]]} (or the bare array).
fn read_pattern(arg: &str) -> Result<PatternSpec> {
    if let Some(b) = BuiltinPattern::from_name(arg) {
        return Ok(PatternSpec::Builtin(b));
    }
    let path = Path::new(arg);
    if !path.exists() {
        let names: Vec<&str> = BuiltinPattern::ALL.iter().map(|b| b.name()).collect();
        bail!(
            "--pattern {arg}: neither a built-in pattern ({}) nor a draft file",
            names.join(", ")
        );
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the draft file {}", path.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: not JSON ({e})", path.display()))?;
    let value = if value.is_array() {
        serde_json::json!({ "draft": value })
    } else {
        value
    };
    let spec: PatternSpec = serde_json::from_value(value).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a draft ({e}); write {{\"draft\": [[1, 0], [0, 1]]}}",
            path.display()
        )
    })?;
    spec.compile()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(spec)
}

/// One results folder per photo, decided (and checked) before any work: PHOTO.fit/ beside
/// the photo, or inside the folder given with -o (created if needed, never removed).
fn output_dirs(args: &FitArgs) -> Result<Vec<PathBuf>> {
    let name = |p: &Path| -> String {
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("photo");
        format!("{stem}.fit")
    };
    let dirs: Vec<PathBuf> = args
        .photos
        .iter()
        .map(|p| match &args.output {
            Some(o) => o.join(name(p)),
            None => p.with_file_name(name(p)),
        })
        .collect();
    for (i, d) in dirs.iter().enumerate() {
        if dirs[..i].contains(d) {
            bail!(
                "two photos would write to the same folder {}: give them different names",
                d.display()
            );
        }
    }
    if let Some(o) = &args.output {
        if o.exists() && !o.is_dir() {
            bail!(
                "-o {}: a file of that name exists; give a folder",
                o.display()
            );
        }
        // Created when the first results are written; its own folder must exist.
        let above = io::parent_dir(o);
        if !o.exists() && !above.is_dir() {
            bail!(
                "cannot write to {}: folder {} does not exist",
                o.display(),
                above.display()
            );
        }
    }
    for d in &dirs {
        results_dir::check_destination(d, &results_dir::FIT)?;
    }
    Ok(dirs)
}

/// Fit one photo into `out`; `bar`: show a progress bar (not while fits run side by side).
fn fit_one(
    args: &FitArgs,
    scene: &Scene,
    given: &Given,
    photo_path: &Path,
    out: &Path,
    bar: bool,
) -> Result<()> {
    let encoding = if args.flat {
        Encoding::Srgb
    } else {
        scene.image.encoding
    };
    let photo = Photo::load(photo_path, encoding)?;
    let flat = args
        .flat
        .then(|| flat_capture(&photo, flat_scale(args), args.focal_35mm))
        .transpose()?;
    let scene = flat.as_ref().map_or(scene, |f| &f.scene);

    let bar = ui::progress(100, "fit", args.quiet || !bar);
    let on_progress = |p: &FitProgress| {
        let stage = match p.stage {
            "register" => 2,
            "start" => 5,
            "refine" | "noise level" => 10 + (p.evaluations as u64).min(85),
            _ => 95,
        };
        bar.set_position(stage);
        let cand = p.candidate.as_deref().unwrap_or("");
        let loss = if p.loss.is_finite() {
            format!("loss {:.4}", p.loss)
        } else {
            String::new()
        };
        bar.set_detail(format!("{} {cand} {} {loss}", p.stage, p.evaluations));
    };
    let (hold, noise_level) = split_holds(&args.hold);
    let opts = FitOptions {
        budget: match args.budget {
            BudgetArg::Fast => Budget::Fast,
            BudgetArg::Default => Budget::Default,
            BudgetArg::Best => Budget::Best,
        },
        method: match args.method {
            MethodArg::GaussNewton => Method::GaussNewton,
            MethodArg::Lbfgs => Method::Lbfgs,
        },
        seed: args.seed,
        predictor: given.predictor,
        fit_gain: !args.fixed_gain,
        iterations: args.iterations,
        texture_weight: args.texture_weight,
        no_refine: args.no_refine,
        rotation_deg: args.rotation,
        hold,
        pattern: given.pattern.cloned(),
        noise_level,
        lattice_densities: flat.as_ref().and_then(|f| f.lattice_densities()),
        weave_family: flat.as_ref().and_then(|f| f.weave_family()),
        weave_draft: flat.as_ref().and_then(|f| f.weave_draft()),
        truth: given.truth,
        progress: Some(&on_progress),
    };
    let mut result = fit(&photo, scene, &opts)?;
    if let Some(f) = flat.as_ref() {
        mark_unfound_lattice(&mut result, f);
    }
    bar.set_position(96);
    bar.set_detail("writing".into());
    results_dir::write(out, &results_dir::FIT, |dir| {
        write_results(&result, &photo, photo_path, flat.as_ref(), dir)
    })?;
    bar.finish_and_clear();

    let r = &result.report;
    for w in &r.warnings {
        ui::note(args.quiet, &format!("warning: {w}"));
    }
    if let Some(f) = flat.as_ref() {
        let why = match f.distance_from {
            "default" => Some("a default".to_string()),
            "yarn lattice" => Some(format!(
                "where the photo's yarns read about {:.0} per inch; the true scale is unknown",
                fabric_fit::flat::NOMINAL_DENSITY
            )),
            _ => None,
        };
        if let Some(why) = why {
            ui::note(
                args.quiet,
                &format!(
                    "note: the densities assume the camera {:.1} cm from the fabric ({why}): \
                     give --distance or --mm-per-pixel, or --hold a density you know",
                    f.distance_m * 100.0
                ),
            );
        }
    }
    if !args.quiet {
        eprintln!("{}", summary(&result, given.truth, photo_path, out));
    }
    if args.json {
        let mut v = serde_json::to_value(r)?;
        v["photo"] = photo_path.display().to_string().into();
        v["output"] = out.display().to_string().into();
        println!("{}", serde_json::to_string(&v)?);
    }
    Ok(())
}

/// A flat photo whose yarn pitches do not stand out of its spectrum: the densities and the
/// weave were not measured, so the answer is not a confident one (the real-photo issue).
fn mark_unfound_lattice(result: &mut FitResult, flat: &FlatCapture) {
    if flat.lattice_found {
        return;
    }
    let q = &mut result.report.quality;
    q.lattice_found = false;
    q.poor = true;
    result.report.warnings.push(
        "the photo's yarn lattice was not found (no yarn pitch stands out of its spectrum): \
         the densities and the weave are guesses; a closer or sharper photo helps"
            .into(),
    );
}

/// The scale a flat photo is fitted at, from the flags.
fn flat_scale(args: &FitArgs) -> FlatScale {
    match (args.distance, args.mm_per_pixel) {
        (Some(d), _) => FlatScale::Distance(d),
        (None, Some(m)) => FlatScale::MmPerPixel(m),
        (None, None) => FlatScale::Unknown,
    }
}

/// `--hold` values: the continuous ones, and the noise level.
fn split_holds(holds: &[Hold]) -> (Vec<(usize, f64)>, Option<i64>) {
    let mut continuous = Vec::new();
    let mut noise = None;
    for h in holds {
        match *h {
            Hold::Continuous(i, v) => continuous.push((i, v)),
            Hold::NoiseLevel(q) => noise = Some(q),
        }
    }
    (continuous, noise)
}

/// The results, into the (temporary) folder `dir`.
fn write_results(
    res: &FitResult,
    photo: &Photo,
    photo_path: &Path,
    flat: Option<&FlatCapture>,
    dir: &Path,
) -> Result<()> {
    std::fs::write(dir.join("params.json"), res.params.to_json_pretty() + "\n")?;
    std::fs::write(dir.join("scene.json"), res.scene.to_json_pretty() + "\n")?;
    let mut report = serde_json::to_value(&res.report)?;
    report["photo"] = photo_path.display().to_string().into();
    if let Some(f) = flat {
        report["capture"] = serde_json::json!({"flat": f});
    }
    std::fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    let ps = res.scene.prepare()?;
    let enc = ps.scene.image.encoding;
    let (preview, crop) = (&res.renders.whole, &res.renders.crop);
    // The three pictures are encoded side by side: PNG encoding is single-threaded.
    let (a, (b, c)) = rayon::join(
        || io::write_png(preview, enc, false, &dir.join("render.png")),
        || {
            rayon::join(
                || {
                    let cmp = comparison(photo, preview, crop, enc);
                    io::write_rgb_png(&cmp, &dir.join("compare.png"))
                },
                || {
                    let lattice = crate::plot::lattice_overlay(photo, &ps, &res.params, enc);
                    io::write_rgb_png(&lattice, &dir.join("lattice.png"))
                },
            )
        },
    );
    a.and(b).and(c)
}

/// Photo | render | difference (×4), for the whole image (top row) and the centre crop at
/// full resolution, magnified (bottom row). `preview` is the whole view at any resolution,
/// `crop` the centre crop at the photo's.
fn comparison(
    photo: &Photo,
    preview: &fabric_model::Image,
    crop_render: &fabric_model::Image,
    enc: fabric_model::scene::Encoding,
) -> image::RgbImage {
    const CELL: u32 = 384;
    let side = photo.side;
    let mut out = image::RgbImage::new(3 * CELL, 2 * CELL);
    let crop = crop_render.width;
    let crop_at = |i: u32, j: u32| crop_render.rgb[(j * crop + i) as usize];
    let to8 = |v: f32| (encode(v, enc) * 255.0).round() as u8;
    let c0 = (side - crop) / 2;
    // The whole image area-averaged (as the loss sees it), the crop magnified.
    let full = [0.0, 0.0, side as f64, side as f64];
    let photo_small = photo.area_resample(full, CELL);
    let ps = preview.width as f64;
    let render_small = Photo::from_linear(preview.width, preview.rgb.clone())
        .area_resample([0.0, 0.0, ps, ps], CELL);
    // Output rows in parallel: the display encoding is a powf per channel.
    let line = 3 * 3 * CELL as usize;
    out.par_chunks_mut(line)
        .enumerate()
        .for_each(|(y, pixels)| {
            let (row, j) = (y as u32 / CELL, y as u32 % CELL);
            for i in 0..CELL {
                let (p, r) = if row == 0 {
                    let k = (j * CELL + i) as usize;
                    (photo_small[k], render_small[k])
                } else {
                    let (ci, cj) = (i * crop / CELL, j * crop / CELL);
                    (photo.at(c0 + ci, c0 + cj), crop_at(ci, cj))
                };
                let d = [0, 1, 2].map(|c| ((p[c] - r[c]).abs() * 4.0).min(1.0));
                let px = [p, r, d];
                for (k, v) in px.iter().enumerate() {
                    let rgb = if k == 2 {
                        v.map(|x| (x.sqrt() * 255.0) as u8)
                    } else {
                        v.map(to8)
                    };
                    let at = 3 * (k * CELL as usize + i as usize);
                    pixels[at..at + 3].copy_from_slice(&rgb);
                }
            }
        });
    out
}

/// A pattern as a person reads it: the built-in's name, or "draft W×H".
fn pattern_words(p: &PatternSpec) -> String {
    match p {
        PatternSpec::Builtin(b) => b.name().to_string(),
        PatternSpec::Draft(d) => format!("draft {}×{}", d.first().map_or(0, |r| r.len()), d.len()),
    }
}

fn summary(res: &FitResult, truth: Option<&FabricParams>, photo: &Path, out: &Path) -> String {
    let r = &res.report;
    let q = &r.quality;
    let mut s = format!(
        "fabricfit: {} → {}/ in {:.1} s: {} (loss {:.4}), SSIM whole {:.3}, crop {:.3} (best shift {:.3}), texture spectrum correlation {:.3}",
        photo.display(),
        out.display(),
        r.timings.total_s,
        pattern_words(&res.params.pattern),
        r.loss.total,
        q.ssim_whole,
        q.ssim_crop,
        q.ssim_crop_best_shift,
        q.spectrum_correlation
    );
    for u in &q.unexplained {
        s += &format!("\n  the model leaves {}: {}", u.what, u.detail);
    }
    if let Some(d) = r.draft.as_ref().filter(|d| d.candidate.is_some()) {
        s += &format!("\n  weave read from the photo: {}", d.reason);
    }
    if let Some(t) = r.texture_restarts.as_ref().filter(|t| t.adopted) {
        if let Some((name, loss)) = &t.continued {
            s += &format!(
                "\n  restarted where the texture was missed: {name} (loss {:.4} → {loss:.4})",
                t.loss_before
            );
        }
    }
    if let Some(c) = &r.colour_orders {
        s += &format!("\n  yarn colour orders: {}", c.reason);
        for (name, y) in [("warp", &res.params.warp), ("weft", &res.params.weft)] {
            if y.has_colour_order() {
                let runs: Vec<String> = y
                    .colour_order
                    .iter()
                    .map(|r| format!("{} of colour {}", r.yarns, r.colour))
                    .collect();
                s += &format!(
                    "\n    {name}: {} colours, repeating {}",
                    y.colour_count(),
                    runs.join(", ")
                );
            }
        }
    }
    if let Some(g) = &r.gaps {
        s += &format!("\n  gaps between yarns: {}", g.reason);
    }
    let reg = &r.registration;
    if reg.found {
        s += &format!(
            "\n  camera: {:.1} mm from the fabric ({:+.1} mm), {:+.2} mm sideways, roll {:+.2}°",
            reg.distance_mm, reg.distance_change_mm, reg.sideways_mm, reg.roll_deg
        );
    }
    if let Some(rot) = &r.rotation {
        s += &turn_line(rot);
    }
    if let Some(phase) = &r.lattice_phase {
        s += &lattice_phase_line(phase);
    }
    let v = res.params.continuous();
    let tv = truth.map(|t| t.continuous());
    s += &format!(
        "\n  {:<24} {:>10}{}",
        "parameter",
        "fitted",
        if truth.is_some() {
            "       true      error"
        } else {
            ""
        }
    );
    if let Some(t) = truth {
        s += &format!(
            "\n  {:<24} {:>10}  {:>9}",
            "pattern",
            res.params.pattern.name(),
            t.pattern.name()
        );
        s += &format!(
            "\n  {:<24} {:>10}  {:>9}",
            "noise_level", res.params.noise_level, t.noise_level
        );
    } else {
        s += &format!("\n  {:<24} {:>10}", "noise_level", res.params.noise_level);
    }
    for (i, spec) in CONTINUOUS.iter().enumerate() {
        let held = r.held.iter().any(|h| h.name == spec.name);
        let mark = if held { " (held)" } else { "" };
        match &tv {
            Some(t) => {
                let err = if spec.name.ends_with("density") {
                    format!("{:+.2} %", (v[i] / t[i] - 1.0) * 100.0)
                } else {
                    format!("{:+.3}", v[i] - t[i])
                };
                s += &format!(
                    "\n  {:<24} {:>10.4}  {:>9.4}  {:>9}{mark}",
                    spec.name, v[i], t[i], err
                )
            }
            None => s += &format!("\n  {:<24} {:>10.4}{mark}", spec.name, v[i]),
        }
    }
    s += &format!("\n  {:<24} {:>10.4}", "gain", r.gain);
    if let Some(t) = &r.truth {
        s += &format!(
            "\n  at the truth: loss {:.4} against the fit's {:.4}; novel view differs by {:.1} % (spectrum correlation {:.3}): {}",
            t.loss,
            t.fit_loss,
            t.novel_view.relative_rms * 100.0,
            t.novel_view.spectrum_correlation,
            match t.verdict {
                Verdict::Agree => "the fit agrees with the truth",
                Verdict::Search => "the search missed the truth (its loss is lower)",
                Verdict::Objective => "the objective prefers the fit's wrong fabric",
            }
        );
    }
    s
}

/// The summary's line for the sample's turn, where one was applied or checked (docs/fit.md
/// §2); nothing where the sample stayed as the scene has it.
fn turn_line(rot: &fabric_fit::report::RotationInfo) -> String {
    match &rot.checked {
        Some(c) => format!(
            "\n  sample turned {:+.1}° by the spectrum, checked unturned: {} (loss {:.5} turned, {:.5} unturned)",
            rot.estimated_deg,
            if c.kept { "the turn stands" } else { "fitted unturned" },
            c.turned_loss,
            c.unturned_loss
        ),
        None if rot.applied => format!(
            "\n  sample turned {:+.1}°{}",
            rot.estimated_deg,
            if rot.given { " (given)" } else { " by the spectrum" }
        ),
        None => String::new(),
    }
}

/// The summary's line for the yarn lattice's phase (docs/fit.md §5f): where the answer took
/// it, the camera's further move; where it did not, why.
fn lattice_phase_line(phase: &fabric_fit::report::LatticePhaseReport) -> String {
    let Some(f) = &phase.found else {
        return "\n  yarn lattice's phase: the model's crops did not line up with the photo's"
            .into();
    };
    if !phase.adopted {
        return format!(
            "\n  yarn lattice's phase: not taken (the loss rose from {:.5} to {:.5})",
            phase.loss_before, phase.loss_after
        );
    }
    let camera = if f.distance_solved {
        let way = |v: f64, neg: &str, pos: &str| if v < 0.0 { neg } else { pos }.to_string();
        format!(
            "the camera {:.3} mm {} (± {:.3}) and {:.3} mm to the {}",
            f.distance_change_mm.abs(),
            way(f.distance_change_mm, "closer", "farther"),
            f.distance_se_mm,
            f.sideways_change_mm.abs(),
            way(f.sideways_change_mm, "left", "right")
        )
    } else {
        "the camera kept (the crops do not pin its distance)".to_string()
    };
    format!(
        "\n  yarn lattice's phase: densities from {} crops, within {:.3} yarn; {camera}",
        f.crops, f.rms_yarns
    )
}
