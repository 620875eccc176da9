//! The pipeline of `fabricfit fit`: register the camera, start from FabricNet's candidates
//! (or from the spectrum and image statistics), measure the densities and the rotation from
//! the spectrum, refine each candidate through the differentiable renderer, search the noise
//! level, and hold what the photo cannot tell (docs/fit.md).

use crate::error::{FitError, Result};
use crate::metrics::{best_shift_ssim, spectrum_correlation, ssim};
use crate::objective::{crop_window, LossSettings, Objective, Terms};
use crate::optimise::{refine, Method, Refined};
use crate::photo::{luminance, photo_scene, Photo};
use crate::register::{register, Registration};
use crate::reparam::Layout;
use crate::spectrum::{
    estimate_densities, estimate_rotation, lattice_match, measure, patch_geometry, DensityEstimate,
};
use crate::uncertainty::{laplace, to_hold, Held, Uncertainty};
use fabric_data::image_io::encode;
use fabric_model::param_table::{index_of, Quantity, System, CONTINUOUS};
use fabric_model::params::PatternSpec;
use fabric_model::params::MAX_NOISE_LEVEL;
use fabric_model::scene::Surface;
use fabric_model::CONTINUOUS_COUNT;
use fabric_model::{
    render, BuiltinPattern, FabricParams, PreparedScene, RenderSettings, Scene, Window,
};
use fabric_net::Predictor;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// How much time a fit may take (docs/results.md measures each).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Budget {
    Fast,
    Default,
    Best,
}

/// What a budget buys.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub loss: LossSettings,
    pub candidates: usize,
    pub iterations: u64,
    pub noise_levels: Vec<u32>,
    pub polish_iterations: u64,
}

impl Budget {
    pub fn plan(self) -> Plan {
        let base = LossSettings::default();
        match self {
            Budget::Fast => Plan {
                loss: LossSettings {
                    lf_size: 48,
                    lf_spp: 8,
                    crop_size: 64,
                    ..base
                },
                candidates: 2,
                iterations: 10,
                noise_levels: vec![0, 3, 6, 10],
                polish_iterations: 4,
            },
            Budget::Default => Plan {
                loss: base,
                candidates: 2,
                iterations: 20,
                noise_levels: vec![0, 2, 4, 6, 8, 10],
                polish_iterations: 8,
            },
            Budget::Best => Plan {
                loss: LossSettings {
                    lf_size: 96,
                    lf_spp: 16,
                    crop_size: 256,
                    ..base
                },
                candidates: 3,
                iterations: 40,
                noise_levels: (0..=MAX_NOISE_LEVEL).collect(),
                polish_iterations: 15,
            },
        }
    }
}

/// Progress of a fit, for a bar.
#[derive(Clone, Debug)]
pub struct Progress {
    pub stage: &'static str,
    pub candidate: Option<String>,
    pub evaluations: usize,
    pub loss: f64,
}

pub type OnProgress<'a> = &'a (dyn Fn(&Progress) + Sync);

pub struct FitOptions<'a> {
    pub budget: Budget,
    pub method: Method,
    pub seed: u64,
    /// FabricNet, or `None` for `--no-net`.
    pub predictor: Option<&'a Predictor>,
    /// Fit an overall gain (the scene's exposure times it).
    pub fit_gain: bool,
    /// Overrides of the budget's plan (benchmarks).
    pub iterations: Option<u64>,
    pub texture_weight: Option<f64>,
    /// Skip the refinement: FabricNet (or the spectrum start) alone.
    pub no_refine: bool,
    /// The sample's in-plane rotation relative to the scene, degrees, instead of the
    /// spectrum's estimate (`Some(0.0)`: trust the scene as it is).
    pub rotation_deg: Option<f64>,
    /// Continuous parameters known in advance: (index into `CONTINUOUS`, value), held there.
    pub hold: Vec<(usize, f64)>,
    pub progress: Option<OnProgress<'a>>,
}

#[derive(Clone, Debug, Serialize)]
pub struct StartInfo {
    pub source: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct RotationInfo {
    /// The spectrum's estimate, or the rotation given with the options.
    pub estimated_deg: f64,
    /// Lattice alignment score at the estimate over the score at the scene's rotation
    /// (`None` when the rotation was given).
    pub score_ratio: Option<f64>,
    pub applied: bool,
    /// The rotation was given, not estimated.
    pub given: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct CandidateReport {
    pub pattern: String,
    pub probability: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spectrum: Option<DensityEstimate>,
    pub start_loss: f64,
    pub final_loss: Terms,
    pub noise_level: i64,
    pub iterations: u64,
    pub evaluations: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct Quality {
    pub ssim_whole: f64,
    pub ssim_crop: f64,
    pub ssim_crop_best_shift: f64,
    pub spectrum_correlation: f64,
    /// RMS of the low-frequency residual relative to the photo's level.
    pub low_frequency_relative_rms: f64,
    pub poor: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    pub register_s: f64,
    pub start_s: f64,
    pub spectrum_s: f64,
    pub refine_s: f64,
    pub noise_search_s: f64,
    pub uncertainty_s: f64,
    pub quality_s: f64,
    pub total_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub photo_side: u32,
    pub budget: Budget,
    pub method: Method,
    pub plan: Plan,
    pub registration: Registration,
    pub rotation: Option<RotationInfo>,
    pub start: StartInfo,
    pub candidates: Vec<CandidateReport>,
    pub pattern: String,
    pub gain: f64,
    pub loss: Terms,
    pub quality: Quality,
    pub uncertainty: Option<Uncertainty>,
    pub held: Vec<Held>,
    pub timings: Timings,
    pub warnings: Vec<String>,
}

pub struct FitResult {
    pub params: FabricParams,
    /// The registered scene at the photo's resolution, its exposure times the fitted gain:
    /// `fabricfit render params.json --scene scene.json` reproduces the fit.
    pub scene: Scene,
    pub report: Report,
}

/// Weight of FabricNet's pattern probability against the loss when candidates are compared
/// (score = loss − T·ln p). Chosen on the first 24 photos of the held-out set of
/// scripts/eval-fit.sh, where any T in (0.006, 0.12) keeps FabricNet's confident choices
/// against small loss differences and still lets a clearly better loss overrule it.
pub const PATTERN_TEMPERATURE: f64 = 0.02;

/// Thresholds of a poor fit (stated in docs/fit.md).
pub const POOR_RELATIVE_RMS: f64 = 0.25;
pub const POOR_SPECTRUM_CORRELATION: f64 = 0.5;

/// The continuous parameters the refinement moves: all but the yarns' maximum inclination,
/// which the paper's Table 2 leaves fixed.
pub fn default_layout(fit_gain: bool) -> Layout {
    Layout {
        free: (0..CONTINUOUS_COUNT)
            .filter(|&i| CONTINUOUS[i].quantity != Quantity::MaxInclination)
            .collect(),
        gain: fit_gain,
    }
}

/// Whether weights were trained for this scene (the camera's pixel count aside).
pub fn same_scene(a: &Scene, b: &Scene) -> bool {
    let norm = |s: &Scene| {
        let mut s = s.clone();
        s.camera.width = 1;
        s.camera.height = 1;
        s.image.vignette_sigma_px = s
            .image
            .vignette_sigma_px
            .map(|v| v / b.camera.height as f64);
        s
    };
    let mut na = norm(a);
    na.image.vignette_sigma_px = a
        .image
        .vignette_sigma_px
        .map(|v| v / a.camera.height as f64);
    let nb = norm(b);
    na == nb
}

fn with_rotation(scene: &Scene, extra_deg: f64) -> Scene {
    let mut s = scene.clone();
    let (Surface::Cylinder { rotation_deg, .. } | Surface::Plane { rotation_deg, .. }) =
        &mut s.surface;
    *rotation_deg += extra_deg;
    s
}

/// Fit one photo under `scene` (the scene as the user gave it).
pub fn fit(photo: &Photo, scene: &Scene, opts: &FitOptions) -> Result<FitResult> {
    let t_all = Instant::now();
    let mut plan = opts.budget.plan();
    if let Some(i) = opts.iterations {
        plan.iterations = i;
    }
    if let Some(w) = opts.texture_weight {
        plan.loss.texture_weight = w;
    }
    let mut timings = Timings::default();
    let mut warnings = Vec::new();
    let say = |stage: &'static str, candidate: Option<String>, evaluations: usize, loss: f64| {
        if let Some(f) = opts.progress {
            f(&Progress {
                stage,
                candidate,
                evaluations,
                loss,
            });
        }
    };

    // 1. The camera.
    say("register", None, 0, f64::NAN);
    let t = Instant::now();
    let nominal = photo_scene(scene, photo.side);
    nominal.prepare()?;
    let (registered, registration) = register(photo, &nominal);
    if let Some(w) = &registration.warning {
        if matches!(scene.surface, Surface::Cylinder { .. }) {
            warnings.push(w.clone());
        }
    }
    timings.register_s = t.elapsed().as_secs_f64();

    // 2. The rotation, from the spectrum of the centre.
    let t = Instant::now();
    let ps0 = registered.prepare()?;
    let mut rotation = None;
    let mut fit_scene = registered.clone();
    if let Some(deg) = opts.rotation_deg {
        fit_scene = with_rotation(&registered, deg);
        rotation = Some(RotationInfo {
            estimated_deg: deg,
            score_ratio: None,
            applied: deg != 0.0,
            given: true,
        });
    } else if let Some(g) = patch_geometry(&ps0, 0.0) {
        if let Some(m) = measure(&ps0, &g, &|x, y| luminance(photo.bilinear(x, y)) as f64) {
            let (deg, ratio) = estimate_rotation(&m);
            // Apply only a clear, non-trivial estimate: a lattice that lines up much better.
            let applied = deg.abs() >= 0.5 && ratio > 1.5;
            if applied {
                fit_scene = with_rotation(&registered, deg);
            }
            rotation = Some(RotationInfo {
                estimated_deg: deg,
                score_ratio: Some(ratio),
                applied,
                given: false,
            });
        }
    }
    let ps = fit_scene.prepare()?;
    timings.spectrum_s += t.elapsed().as_secs_f64();

    // 3. The start.
    say("start", None, 0, f64::NAN);
    let t = Instant::now();
    let mut starts: Vec<(FabricParams, Option<f64>)> = Vec::new();
    let mut start_note = None;
    let net = match opts.predictor {
        Some(p) if same_scene(&p.meta.dataset.scene, scene) => Some(p),
        Some(_) => {
            start_note = Some(
                "the weights were trained for another scene: started from the spectrum and image statistics alone".to_string(),
            );
            warnings.push(start_note.clone().unwrap());
            None
        }
        None => {
            start_note =
                Some("--no-net: started from the spectrum and image statistics alone".into());
            None
        }
    };
    if let Some(p) = net {
        let (whole, crop) = photo.net_views(&p.meta.dataset.views, p.view_size() as u32);
        for c in p
            .candidates(&whole, &crop)?
            .into_iter()
            .take(plan.candidates.max(2))
        {
            starts.push((c.params, Some(c.probability)));
        }
    } else {
        for pat in BuiltinPattern::ALL {
            starts.push((FabricParams::defaults(PatternSpec::Builtin(pat)), None));
        }
    }
    timings.start_s = t.elapsed().as_secs_f64();

    let objective = Objective::new(photo, &ps, plan.loss, &starts[0].0, opts.seed)?;
    if objective.mask_len() < 16 {
        return Err(FitError::Invalid(
            "the scene shows almost no fabric at this photo's framing".into(),
        ));
    }
    let mut layout = default_layout(opts.fit_gain);
    layout.free.retain(|i| !opts.hold.iter().any(|h| h.0 == *i));
    let apply_hold = |p: &mut FabricParams| {
        for &(i, v) in &opts.hold {
            CONTINUOUS[i].set(p, v);
        }
    };
    let gain0 = 1.0;
    // Without FabricNet: diffuse colour from the photo's mean.
    for (p, _) in starts.iter_mut() {
        if net.is_none() {
            colour_from_photo(&objective, &layout, p);
        }
        apply_hold(p);
    }

    // 4. Densities from the spectrum, per candidate: a wide match, the octave check (a
    // pattern's harmonics also line up at twice or half the pitch), then two narrow matches
    // at the chosen densities, where the model's and the photo's peaks coincide.
    let t = Instant::now();
    let geometry = patch_geometry(&ps, 0.0);
    let photo_marginals = geometry
        .as_ref()
        .and_then(|g| measure(&ps, g, &|x, y| luminance(photo.bilinear(x, y)) as f64));
    let mut spectra: Vec<Option<DensityEstimate>> = Vec::new();
    let density_held = [System::Warp, System::Weft].map(|y| {
        opts.hold
            .iter()
            .any(|h| h.0 == index_of(y, Quantity::Density))
    });
    for (p, _) in starts.iter_mut() {
        let mut est = None;
        if let (Some(g), Some(m)) = (&geometry, &photo_marginals) {
            let valid = |d: f64| d.is_finite() && (30.0..=500.0).contains(&d);
            // A density given with --hold is neither measured nor octave-checked.
            let apply = |p: &mut FabricParams, e: &DensityEstimate| {
                if !density_held[0] && e.correlation[0] > 0.3 && valid(e.warp_density) {
                    p.warp.density = e.warp_density;
                }
                if !density_held[1] && e.correlation[1] > 0.3 && valid(e.weft_density) {
                    p.weft.density = e.weft_density;
                }
            };
            if !density_held[0] {
                p.warp.density = p.warp.density.clamp(45.0, 335.0);
            }
            if !density_held[1] {
                p.weft.density = p.weft.density.clamp(45.0, 335.0);
            }
            let range = if net.is_some() {
                (0.6, 1.0 / 0.6)
            } else {
                (0.4, 3.5)
            };
            if let Some(e) = estimate_densities(p, &ps, g, m, range) {
                apply(p, &e);
                est = Some(e);
            }
            // The octave check: a comb at twice the pitch hits every other true peak, so
            // the per-axis match can land an octave off (FabricNet's estimate does not settle
            // it: at the ends of Table 2's range it is off by more than ×1.6). The 2-D
            // lattice decides among ×½, ×1, ×2 per axis (`spectrum::lattice_match`).
            let base = p.clone();
            let mut best = (f64::MIN, base.clone());
            let factors = |held: bool| {
                if held {
                    &[1.0][..]
                } else {
                    &[1.0, 0.5, 2.0][..]
                }
            };
            for &fw in factors(density_held[0]) {
                for &ft in factors(density_held[1]) {
                    let mut q = base.clone();
                    q.warp.density *= fw;
                    q.weft.density *= ft;
                    if !valid(q.warp.density) || !valid(q.weft.density) {
                        continue;
                    }
                    if let Some(c) = lattice_match(&q, &ps, g, m) {
                        if c > best.0 + 1e-9 {
                            best = (c, q);
                        }
                    }
                }
            }
            *p = best.1;
            for _ in 0..2 {
                if let Some(e) = estimate_densities(p, &ps, g, m, (0.9, 1.1)) {
                    apply(p, &e);
                    est = Some(e);
                }
            }
        }
        spectra.push(est);
    }
    timings.spectrum_s += t.elapsed().as_secs_f64();

    // Without FabricNet, keep the starts that explain the photo best.
    let mut scored: Vec<(usize, f64)> = starts
        .iter()
        .enumerate()
        .map(|(i, (p, _))| {
            let l = objective
                .evaluate(&layout, p, gain0, false)
                .map(|e| e.terms.total)
                .unwrap_or(f64::MAX);
            (i, l)
        })
        .collect();
    if net.is_none() {
        scored.sort_by(|a, b| a.1.total_cmp(&b.1));
    }
    scored.truncate(plan.candidates.max(2).min(scored.len()));

    // 5. Refine each candidate, search Q, polish.
    let mut results: Vec<(Refined, CandidateReport)> = Vec::new();
    for &(i, start_loss) in &scored {
        let (start, prob) = &starts[i];
        let name = start.pattern.name().to_string();
        let t = Instant::now();
        let cb = |n: usize, l: f64| say("refine", Some(name.clone()), n, l);
        let mut r = if opts.no_refine {
            refine(&objective, &layout, start, gain0, opts.method, 0, None)?
        } else {
            refine(
                &objective,
                &layout,
                start,
                gain0,
                opts.method,
                plan.iterations,
                Some(&cb),
            )?
        };
        timings.refine_s += t.elapsed().as_secs_f64();
        if !opts.no_refine {
            let t = Instant::now();
            let mut best = (r.terms.total, r.params.noise_level);
            for &q in &plan.noise_levels {
                let mut p = r.params.clone();
                p.noise_level = q as i64;
                if p.noise_level == r.params.noise_level {
                    continue;
                }
                let l = objective.evaluate(&layout, &p, r.gain, false)?.terms.total;
                say("noise level", Some(name.clone()), q as usize, l);
                if l < best.0 {
                    best = (l, q as i64);
                }
            }
            timings.noise_search_s += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let mut p = r.params.clone();
            p.noise_level = best.1;
            let before = r.iterations;
            let evals = r.evaluations;
            r = refine(
                &objective,
                &layout,
                &p,
                r.gain,
                opts.method,
                plan.polish_iterations,
                Some(&cb),
            )?;
            r.iterations += before;
            r.evaluations += evals;
            timings.refine_s += t.elapsed().as_secs_f64();
        }
        let rep = CandidateReport {
            pattern: name,
            probability: *prob,
            spectrum: spectra[i].clone(),
            start_loss,
            final_loss: r.terms,
            noise_level: r.params.noise_level,
            iterations: r.iterations,
            evaluations: r.evaluations,
        };
        results.push((r, rep));
    }
    // The pattern: the loss as a negative log-likelihood at temperature PATTERN_TEMPERATURE,
    // FabricNet's probability as the prior.
    // Without refinement (`--no-refine`, "FabricNet alone") the network's own choice stands.
    let score = |r: &(Refined, CandidateReport)| {
        let prior = r.1.probability.map_or(0.0, |p| p.max(1e-6).ln());
        if opts.no_refine && r.1.probability.is_some() {
            -prior
        } else {
            r.0.terms.total - PATTERN_TEMPERATURE * prior
        }
    };
    let best = results
        .iter()
        .enumerate()
        .min_by(|a, b| score(a.1).total_cmp(&score(b.1)))
        .map(|(i, _)| i)
        .expect("at least one candidate");
    let candidates: Vec<CandidateReport> = results.iter().map(|r| r.1.clone()).collect();
    let (mut chosen, _) = results.swap_remove(best);

    // 6. What the photo can tell.
    let t = Instant::now();
    let mut held: Vec<Held> = opts
        .hold
        .iter()
        .map(|&(i, value)| Held {
            name: CONTINUOUS[i].name.to_string(),
            value,
            reason: "given".into(),
        })
        .collect();
    let mut uncertainty = None;
    if !opts.no_refine {
        let ev = objective.evaluate(&layout, &chosen.params, chosen.gain, true)?;
        let v = chosen.params.continuous();
        let mut values: Vec<f64> = layout.free.iter().map(|&i| v[i]).collect();
        if layout.gain {
            values.push(chosen.gain);
        }
        let u = laplace(
            &layout,
            &values,
            &ev.residuals,
            ev.jacobian.as_deref().unwrap_or(&[]),
        );
        let hold = to_hold(&u);
        if !hold.is_empty() {
            let mut p = chosen.params.clone();
            let mut gain = chosen.gain;
            let mut free = layout.clone();
            let names = layout.names();
            for (k, why, to_default) in &hold {
                let value = if *k < layout.free.len() {
                    let pi = layout.free[*k];
                    if *to_default {
                        CONTINUOUS[pi].set(&mut p, CONTINUOUS[pi].default);
                    }
                    CONTINUOUS[pi].get(&p)
                } else {
                    if *to_default {
                        gain = 1.0;
                    }
                    gain
                };
                held.push(Held {
                    name: names[*k].to_string(),
                    value,
                    reason: why.clone(),
                });
            }
            free.free = layout
                .free
                .iter()
                .enumerate()
                .filter(|(k, _)| !hold.iter().any(|h| h.0 == *k))
                .map(|(_, &i)| i)
                .collect();
            free.gain = layout.gain && !hold.iter().any(|h| h.0 == layout.free.len());
            let polished = refine(
                &objective,
                &free,
                &p,
                gain,
                opts.method,
                plan.polish_iterations,
                None,
            )?;
            let (iters, evals) = (chosen.iterations, chosen.evaluations);
            chosen = polished;
            chosen.iterations += iters;
            chosen.evaluations += evals;
        }
        uncertainty = Some(u);
    }
    timings.uncertainty_s = t.elapsed().as_secs_f64();

    // 7. How good is it.
    let t = Instant::now();
    let mut out_scene = fit_scene.clone();
    out_scene.image.exposure *= chosen.gain;
    let quality = quality(
        photo,
        &out_scene.prepare()?,
        &chosen.params,
        &objective,
        chosen.gain,
        opts.seed,
    )?;
    if let Some(w) = &quality.warning {
        warnings.push(w.clone());
    }
    timings.quality_s = t.elapsed().as_secs_f64();
    timings.total_s = t_all.elapsed().as_secs_f64();
    let params = chosen.params.clone();
    params.validate().map_err(|e| {
        FitError::Invalid(format!(
            "internal error: the fit left the valid range ({})",
            e.iter()
                .map(|f| f.to_string())
                .collect::<Vec<_>>()
                .join("; ")
        ))
    })?;
    Ok(FitResult {
        report: Report {
            photo_side: photo.side,
            budget: opts.budget,
            method: opts.method,
            plan,
            registration,
            rotation,
            start: StartInfo {
                source: if net.is_some() {
                    "fabricnet".into()
                } else {
                    "spectrum and image statistics".into()
                },
                note: start_note,
            },
            candidates,
            pattern: params.pattern.name().to_string(),
            gain: chosen.gain,
            loss: chosen.terms,
            quality,
            uncertainty,
            held,
            timings,
            warnings,
        },
        params,
        scene: out_scene,
    })
}

/// Scale the diffuse colours so the render's mean fabric colour matches the photo's.
fn colour_from_photo(objective: &Objective, layout: &Layout, p: &mut FabricParams) {
    for _ in 0..2 {
        let _ = layout;
        let Ok(Some((model, photo))) = objective.mean_colours(p) else {
            return;
        };
        for c in 0..3 {
            let ratio = if model[c] > 1e-6 {
                photo[c] / model[c]
            } else {
                1.0
            };
            for y in [&mut p.warp, &mut p.weft] {
                y.diffuse[c] = (y.diffuse[c] * ratio).clamp(0.02, 0.98);
            }
        }
    }
}

/// Photo and render compared: SSIM of the whole view and of the crop, and phase-tolerant
/// measures.
fn quality(
    photo: &Photo,
    ps: &PreparedScene,
    params: &FabricParams,
    objective: &Objective,
    gain: f64,
    seed: u64,
) -> Result<Quality> {
    let enc = ps.scene.image.encoding;
    let side = photo.side;
    let display = |p: [f32; 3]| encode(luminance(p.map(|v| v.clamp(0.0, 1.0))), enc) as f64;
    // Whole view, 128², on fully covered pixels; 256 spp so that the render is as smooth as
    // the photo's area average (16 spp leaves ~13 % noise, which SSIM would count).
    let n = 128u32;
    let st = RenderSettings {
        window: Window::full(ps),
        width: n,
        height: n,
        spp: 256,
        seed,
    };
    let img = render(params, ps, &st, None)?;
    let mask: Vec<bool> = img.coverage.iter().map(|&c| c >= 1.0).collect();
    let pw: Vec<f64> = photo
        .area_resample([0.0, 0.0, side as f64, side as f64], n)
        .into_iter()
        .map(display)
        .collect();
    let rw: Vec<f64> = img.rgb.iter().map(|&p| display(p)).collect();
    let ssim_whole = ssim(&pw, &rw, n as usize, n as usize, Some(&mask));
    // Crop, full resolution.
    let c = 128u32.min(side);
    let win = crop_window(side, c);
    let st = RenderSettings {
        window: win,
        width: c,
        height: c,
        spp: 4,
        seed: seed ^ 0xc0,
    };
    let cr = render(params, ps, &st, None)?;
    let pc: Vec<f64> = (win.y0 as u32..win.y1 as u32)
        .flat_map(|y| (win.x0 as u32..win.x1 as u32).map(move |x| (x, y)))
        .map(|(x, y)| display(photo.at(x, y)))
        .collect();
    let rc: Vec<f64> = cr.rgb.iter().map(|&p| display(p)).collect();
    let cs = c as usize;
    let ssim_crop = ssim(&pc, &rc, cs, cs, None);
    // One weave repeat, in pixels, bounds the shift.
    let pat = params.pattern.compile()?;
    let mm_px = 25.4 / params.warp.density.min(params.weft.density);
    let repeat_mm = mm_px * pat.warps().max(pat.wefts()) as f64;
    let px_per_mm = 1.0 / crate::spectrum::centre_mm_per_px(ps).unwrap_or(1.0);
    let reach = ((repeat_mm * px_per_mm).ceil() as usize).clamp(2, 12);
    let ssim_crop_best_shift = best_shift_ssim(&pc, &rc, cs, reach);
    let spectrum_correlation = if cs.is_power_of_two() {
        spectrum_correlation(&pc, &rc, cs)
    } else {
        f64::NAN
    };
    let rel = objective.low_frequency_relative_rms(params, gain)?;
    // NaN counts as poor.
    let poor = rel.is_nan()
        || rel > POOR_RELATIVE_RMS
        || spectrum_correlation.is_nan()
        || spectrum_correlation < POOR_SPECTRUM_CORRELATION;
    let warning = poor.then(|| {
        format!(
            "poor fit: the render differs from the photo by {:.0} % RMS at low frequency (threshold {:.0} %) and its texture spectrum correlates {:.2} with the photo's (threshold {:.2}); is this a photo of a woven fabric under this scene?",
            rel * 100.0,
            POOR_RELATIVE_RMS * 100.0,
            spectrum_correlation,
            POOR_SPECTRUM_CORRELATION
        )
    });
    Ok(Quality {
        ssim_whole,
        ssim_crop,
        ssim_crop_best_shift,
        spectrum_correlation,
        low_frequency_relative_rms: rel,
        poor,
        warning,
    })
}
