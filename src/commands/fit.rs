//! `fabricfit fit`: photos in, a folder of results per photo out (params.json, scene.json,
//! render.png, compare.png, report.json), written whole or not at all.

use crate::cli::{BudgetArg, FitArgs, MethodArg};
use crate::commands::train::default_weights;
use crate::io;
use crate::ui;
use anyhow::{bail, Context, Result};
use fabric_data::image_io::{encode, TEMP_PREFIX};
use fabric_fit::fit::Progress as FitProgress;

use fabric_fit::{fit, Budget, FitOptions, FitResult, Method, Photo};
use fabric_model::param_table::CONTINUOUS;
use fabric_model::{render, FabricParams, RenderSettings, Scene};
use fabric_net::Predictor;
use std::path::{Path, PathBuf};

pub fn run(args: &FitArgs) -> Result<()> {
    let scene = io::read_scene(args.scene.as_deref())?;
    scene.prepare().context("scene")?;
    let truth = match &args.truth {
        Some(p) => Some(io::read_params(p)?),
        None => None,
    };
    let predictor = if args.no_net {
        None
    } else {
        let w = args.weights.clone().unwrap_or_else(default_weights);
        Some(Predictor::load(&w).with_context(|| format!("FabricNet weights {}", w.display()))?)
    };
    let outputs = output_dirs(args)?;
    let mut failed = 0;
    for (photo, out) in args.photos.iter().zip(&outputs) {
        if let Err(e) = fit_one(args, &scene, predictor.as_ref(), truth.as_ref(), photo, out) {
            if args.photos.len() == 1 {
                return Err(e);
            }
            ui::print_error(&e.context(photo.display().to_string()));
            failed += 1;
        }
    }
    if failed > 0 {
        bail!(
            "{failed} of {} photos could not be fitted",
            args.photos.len()
        );
    }
    Ok(())
}

/// One output folder per photo, decided (and checked) before any work.
fn output_dirs(args: &FitArgs) -> Result<Vec<PathBuf>> {
    let stem = |p: &Path| -> String {
        p.file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("photo")
            .to_string()
    };
    let dirs: Vec<PathBuf> = match (&args.output, args.photos.len()) {
        (Some(o), 1) => vec![o.clone()],
        (Some(o), _) => args.photos.iter().map(|p| o.join(stem(p))).collect(),
        (None, _) => args
            .photos
            .iter()
            .map(|p| p.with_file_name(format!("{}.fit", stem(p))))
            .collect(),
    };
    for (i, d) in dirs.iter().enumerate() {
        if dirs[..i].contains(d) {
            bail!(
                "two photos would write to the same folder {}: give them different names",
                d.display()
            );
        }
    }
    if let (Some(o), true) = (&args.output, args.photos.len() > 1) {
        std::fs::create_dir_all(o).with_context(|| format!("cannot create {}", o.display()))?;
    }
    Ok(dirs)
}

fn fit_one(
    args: &FitArgs,
    scene: &Scene,
    predictor: Option<&Predictor>,
    truth: Option<&FabricParams>,
    photo_path: &Path,
    out: &Path,
) -> Result<()> {
    io::check_output_dir(out)?;
    remove_stale_temps(&io::parent_dir(out));
    let photo = Photo::load(photo_path, scene.image.encoding)?;

    let bar = ui::progress(100, "fit", args.quiet);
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
        predictor,
        fit_gain: !args.fixed_gain,
        iterations: args.iterations,
        texture_weight: args.texture_weight,
        no_refine: args.no_refine,
        rotation_deg: args.rotation,
        hold: args.hold.clone(),
        progress: Some(&on_progress),
    };
    let result = fit(&photo, scene, &opts)?;
    bar.set_position(96);
    bar.set_detail("writing".into());
    write_outputs(&result, &photo, photo_path, out, args.seed)?;
    bar.finish_and_clear();

    let r = &result.report;
    for w in &r.warnings {
        ui::note(args.quiet, &format!("warning: {w}"));
    }
    if !args.quiet {
        eprintln!("{}", summary(&result, truth, photo_path, out));
    }
    if args.json {
        let mut v = serde_json::to_value(r)?;
        v["photo"] = photo_path.display().to_string().into();
        v["output"] = out.display().to_string().into();
        println!("{}", serde_json::to_string(&v)?);
    }
    Ok(())
}

/// Leftover temporary folders of interrupted fits (their process is gone).
fn remove_stale_temps(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(rest) = name.strip_prefix(TEMP_PREFIX) else {
            continue;
        };
        let pid = rest.split('-').next().and_then(|p| p.parse::<u32>().ok());
        if let Some(pid) = pid {
            if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

/// Everything into a temporary folder beside the output, then one rename: an interrupted
/// fit leaves no half-written results under the output's name.
fn write_outputs(
    res: &FitResult,
    photo: &Photo,
    photo_path: &Path,
    out: &Path,
    seed: u64,
) -> Result<()> {
    let parent = io::parent_dir(out);
    let name = out.file_name().and_then(|n| n.to_str()).unwrap_or("fit");
    let tmp = parent.join(format!("{TEMP_PREFIX}{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let written = (|| -> Result<()> {
        std::fs::write(tmp.join("params.json"), res.params.to_json_pretty() + "\n")?;
        std::fs::write(tmp.join("scene.json"), res.scene.to_json_pretty() + "\n")?;
        let mut report = serde_json::to_value(&res.report)?;
        report["photo"] = photo_path.display().to_string().into();
        std::fs::write(
            tmp.join("report.json"),
            serde_json::to_string_pretty(&report)? + "\n",
        )?;
        let ps = res.scene.prepare()?;
        let st = RenderSettings::full(&ps, 2, seed);
        let img = render(&res.params, &ps, &st, None)?;
        io::write_png(
            &img,
            ps.scene.image.encoding,
            false,
            &tmp.join("render.png"),
        )?;
        let cmp = comparison(photo, &img, ps.scene.image.encoding);
        io::write_rgb_png(&cmp, &tmp.join("compare.png"))?;
        Ok(())
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e.context(format!("cannot write the results to {}", out.display())));
    }
    if out.exists() {
        let old = parent.join(format!("{TEMP_PREFIX}{}-old-{name}", std::process::id()));
        std::fs::rename(out, &old).with_context(|| format!("cannot replace {}", out.display()))?;
        std::fs::rename(&tmp, out).with_context(|| format!("cannot write {}", out.display()))?;
        let _ = std::fs::remove_dir_all(&old);
    } else {
        std::fs::rename(&tmp, out).with_context(|| format!("cannot write {}", out.display()))?;
    }
    Ok(())
}

/// Photo | render | difference (×4), for the whole image (top row) and the centre crop at
/// full resolution, magnified (bottom row).
fn comparison(
    photo: &Photo,
    render: &fabric_model::Image,
    enc: fabric_model::scene::Encoding,
) -> image::RgbImage {
    const CELL: u32 = 384;
    let side = photo.side;
    let mut out = image::RgbImage::new(3 * CELL, 2 * CELL);
    let render_at = |x: u32, y: u32| render.rgb[(y * render.width + x) as usize];
    let to8 = |v: f32| (encode(v, enc) * 255.0).round() as u8;
    let crop = (CELL / 3).min(side);
    let c0 = (side - crop) / 2;
    // The whole image area-averaged (as the loss sees it), the crop magnified.
    let full = [0.0, 0.0, side as f64, side as f64];
    let photo_small = photo.area_resample(full, CELL);
    let render_small = Photo::from_linear(side, render.rgb.clone()).area_resample(full, CELL);
    for row in 0..2u32 {
        for j in 0..CELL {
            for i in 0..CELL {
                let (p, r) = if row == 0 {
                    let k = (j * CELL + i) as usize;
                    (photo_small[k], render_small[k])
                } else {
                    let (x, y) = (c0 + i * crop / CELL, c0 + j * crop / CELL);
                    (photo.at(x, y), render_at(x, y))
                };
                let d = [0, 1, 2].map(|c| ((p[c] - r[c]).abs() * 4.0).min(1.0));
                let px = [p, r, d];
                for (k, v) in px.iter().enumerate() {
                    let rgb = if k == 2 {
                        v.map(|x| (x.sqrt() * 255.0) as u8)
                    } else {
                        v.map(to8)
                    };
                    out.put_pixel(k as u32 * CELL + i, row * CELL + j, image::Rgb(rgb));
                }
            }
        }
    }
    out
}

fn summary(res: &FitResult, truth: Option<&FabricParams>, photo: &Path, out: &Path) -> String {
    let r = &res.report;
    let q = &r.quality;
    let mut s = format!(
        "fabricfit: {} → {}/ in {:.1} s: {} (loss {:.4}), SSIM whole {:.3}, crop {:.3} (best shift {:.3}), texture spectrum correlation {:.3}",
        photo.display(),
        out.display(),
        r.timings.total_s,
        r.pattern,
        r.loss.total,
        q.ssim_whole,
        q.ssim_crop,
        q.ssim_crop_best_shift,
        q.spectrum_correlation
    );
    let reg = &r.registration;
    if reg.found {
        s += &format!(
            "\n  camera: {:.1} mm from the fabric ({:+.1} mm), {:+.2} mm sideways, roll {:+.2}°",
            reg.distance_mm, reg.distance_change_mm, reg.sideways_mm, reg.roll_deg
        );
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
    s
}
