//! The pipeline of `fabricfit fit` (docs/fit.md), as named stages:
//!
//! 1. [`register_camera`]: the camera from the cylinder's silhouette;
//! 2. [`sample_rotation`]: the sample's in-plane rotation from the spectrum;
//! 3. [`make_starts`]: FabricNet's candidates (or every pattern at its defaults);
//! 4. [`StartMeasures`]: the yarn densities of each start from the spectrum, and its yarn
//!    colours from the photo's two colour clusters ([`colour_start`]);
//! 5. [`keep_candidates`]: without FabricNet, the starts worth refining;
//! 6. [`refine_candidates`]: per candidate the noise level, judged with the start's colours
//!    and with its albedos solved at each level (`albedo.rs`), and short runs of both tracks
//!    ([`refine_head`]); the better one's warp and weft exchanged ([`swap_restarts`]); the
//!    texture crop lined up with the photo's pixels at the best head ([`align_crop_at`]);
//!    then, for those that can still win, Gauss–Newton (or L-BFGS) and a polish of each
//!    track ([`refine_tail`]), the lower loss kept;
//! 7. [`choose`]: the pattern, the loss against FabricNet's prior; [`register_again`]: the
//!    camera registered again with the answer as the silhouette's fabric (and the crop lined
//!    up there again); [`draft_candidate`]:
//!    the draft read from the photo, where it is another weave and fits better for its size,
//!    else its lattice's densities ([`adopt_read_lattice`]); [`lattice_phase_stage`]: the
//!    densities and the camera's distance from the yarn lattice's phase across the photo;
//! 8. [`hold_unconstrained`]: hold what the photo cannot tell, if that costs no fit;
//! 10. [`quality`]: how the answer compares with the photo; where its residual shows
//!     stripes, 9a. [`colour_orders_stage`]: the yarns' colour orders (`colour_order.rs`),
//!     and the quality again for an answer with them; 9a′. [`phase_with_orders`]: where
//!     they entered and the lattice's phase had not stood, the phase again with them;
//! 9. [`check_truth`]: on a synthetic photo, the objective at the truth (of the final
//!    answer, so after the quality stage).

use crate::colour_order::fit_colour_orders;
use crate::error::{FitError, Result};
use crate::gaps::GapReport;
use crate::metrics::{best_shift_ssim, spectrum_correlation, ssim};
use crate::novel::novel_view_error;
use crate::objective::{crop_window, Evaluation, Objective};
use crate::optimise::{refine, refine_gain, Method, Refined};
use crate::photo::{luminance, photo_scene, Photo};
use crate::register::{moved_camera, register, register_with, Registration};
use crate::reparam::Layout;
pub use crate::report::{
    Budget, CandidateReport, ColourOrderReport, CropAlignment, DraftReport, LatticePhaseReport,
    Plan, Quality, ReadLattice, Report, RotationInfo, StartInfo, TextureRestartReport, Timings,
    TruthCheck, Verdict,
};
use crate::spectrum::{
    estimate_rotation_within, fit_densities, measure, patch_geometry, ModelPatch,
};
use crate::spectrum::{DensityEstimate, Marginals, PatchGeometry};
use crate::uncertainty::{apply_holds, laplace, to_hold, Held, Uncertainty};
use fabric_data::dataset::ViewSpec;
use fabric_data::image_io::encode;
use fabric_model::param_table::{index_of, Quantity, Sampling, System, CONTINUOUS};
use fabric_model::params::{PatternSpec, MAX_NOISE_LEVEL};
use fabric_model::scene::Surface;
use fabric_model::{render, FabricParams, PreparedScene, RenderSettings, Scene};
use fabric_model::{BuiltinPattern, CONTINUOUS_COUNT};
use fabric_net::Predictor;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::time::Instant;

impl Budget {
    pub fn plan(self) -> Plan {
        use crate::objective::LossSettings;
        let base = LossSettings::default();
        match self {
            Budget::Fast => Plan {
                loss: LossSettings {
                    lf_size: 24,
                    lf_spp: 64,
                    crop_size: 64,
                    crop_spp: 4,
                    ..base
                },
                candidates: 2,
                iterations: 10,
                noise_levels: vec![0, 3, 6, 10],
                start_noise_grid: vec![0, 2, 4, 6, 8, 10],
                start_noise_levels: vec![],
                start_at_own_level: false,
                start_iterations: 3,
                polish_iterations: 4,
                lattice_scan: false,
                read_draft: false,
                reregister: false,
                align_crop: true,
                texture_restarts: false,
                lattice_phase: false,
            },
            Budget::Default => Plan {
                loss: base,
                candidates: 2,
                iterations: 20,
                noise_levels: vec![0, 2, 4, 6, 8, 10],
                start_noise_grid: (0..=MAX_NOISE_LEVEL).collect(),
                start_noise_levels: vec![],
                start_at_own_level: false,
                start_iterations: 4,
                polish_iterations: 8,
                lattice_scan: false,
                read_draft: true,
                reregister: true,
                align_crop: true,
                texture_restarts: true,
                lattice_phase: true,
            },
            Budget::Best => Plan {
                loss: LossSettings {
                    lf_size: 48,
                    lf_spp: 256,
                    crop_size: 256,
                    crop_spp: 8,
                    ..base
                },
                candidates: 3,
                iterations: 40,
                noise_levels: (0..=MAX_NOISE_LEVEL).collect(),
                start_noise_grid: (0..=MAX_NOISE_LEVEL).collect(),
                start_noise_levels: vec![],
                start_at_own_level: true,
                start_iterations: 5,
                polish_iterations: 15,
                lattice_scan: true,
                read_draft: true,
                reregister: true,
                align_crop: true,
                texture_restarts: true,
                lattice_phase: true,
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
    /// The weave, known in advance (`--pattern`).
    pub pattern: Option<PatternSpec>,
    /// The noise level Q, known in advance (`--hold noise_level=Q`).
    pub noise_level: Option<i64>,
    /// The densities (warp, weft) the photo's yarn lattice reads with no model
    /// (`yarn_lattice.rs`, a flat photo's): every start begins there and the spectrum may
    /// move them only within [`LATTICE_SPAN`], so that it cannot take a weave repeat or a
    /// harmonic for the yarns.
    pub lattice_densities: Option<[f64; 2]>,
    /// The weave family the photo's spectrum reads with no model (`weave_family.rs`, a
    /// flat photo's): without FabricNet, only that family's built-ins start.
    pub weave_family: Option<crate::weave_family::WeaveFamily>,
    /// The draft the photo's spectrum reads where its repeat is none of the built-ins
    /// (`FlatCapture::weave_draft`): it and its complement start beside the family's
    /// built-ins, the first of them kept, and the loss chooses.
    pub weave_draft: Option<Vec<Vec<u8>>>,
    /// The true parameters of a synthetic photo: the report then judges the objective and
    /// the search at them ([`check_truth`]).
    pub truth: Option<&'a FabricParams>,
    pub progress: Option<OnProgress<'a>>,
}

pub struct FitResult {
    pub params: FabricParams,
    /// The registered scene at the photo's resolution, its exposure times the fitted gain:
    /// `fabricfit render params.json --scene scene.json` reproduces the fit.
    pub scene: Scene,
    pub report: Report,
    /// The answer's renders the quality stage compared with the photo (`render.png`,
    /// `compare.png`).
    pub renders: Renders,
}

/// The answer rendered as the quality stage compares it with the photo.
pub struct Renders {
    /// The whole view, at most [`PREVIEW_SIDE`]² ([`render_preview`]).
    pub whole: fabric_model::Image,
    /// The photo's centre crop (`objective::crop_window`, at most 128²) at its resolution.
    pub crop: fabric_model::Image,
}

/// The sample's turn is searched within this where the photo's yarn lattice was found on
/// its axes (their band is ±4°).
pub const LATTICE_ROTATION_LIMIT_DEG: f64 = 5.0;

/// How far the spectrum may move densities that the photo's yarn lattice gave (×): well
/// inside an octave, wide enough for the lattice's error on broad real peaks.
pub const LATTICE_SPAN: (f64, f64) = (0.85, 1.0 / 0.85);

/// Weight of FabricNet's pattern probability against the loss when candidates are compared
/// (score = loss − T·ln p). Chosen on the first 24 photos of the held-out set of
/// scripts/eval-fit.sh, where any T in (0.006, 0.12) keeps FabricNet's confident choices
/// against small loss differences and still lets a clearly better loss overrule it.
pub const PATTERN_TEMPERATURE: f64 = 0.02;

/// Densities (not held by the user) that ended within 0.5 % of a bound of the accepted
/// range, worded "warp.density 407.5 yarns/inch".
pub fn densities_at_bound(params: &FabricParams, hold: &[(usize, f64)]) -> Vec<String> {
    use fabric_model::param_table::{Quantity, CONTINUOUS};
    let values = params.continuous();
    CONTINUOUS
        .iter()
        .enumerate()
        .filter(|(i, spec)| spec.quantity == Quantity::Density && !hold.iter().any(|h| h.0 == *i))
        .filter(|(i, spec)| {
            let v = values[*i];
            v <= spec.valid.min * 1.005 || v >= spec.valid.max * 0.995
        })
        .map(|(i, spec)| format!("{} {:.1} {}", spec.name, values[i], spec.unit))
        .collect()
}

/// Thresholds of a poor fit (stated in docs/fit.md): the whole view's residual against the
/// photo's own contrast, and the crop's texture spectrum.
pub const POOR_RESIDUAL_OVER_CONTRAST: f64 = 0.5;
pub const POOR_SPECTRUM_CORRELATION: f64 = 0.5;

/// Holding what the photo cannot tell may raise the loss by at most this fraction; beyond,
/// the photo did tell, and the free fit stands.
pub const HOLD_LOSS_TOLERANCE: f64 = 0.02;

/// A novel-view difference above this is visible: the same fabric rendered with another
/// sample seed differs by 0.5–2.4 % (docs/results.md).
pub const VISIBLE_NOVEL_VIEW_ERROR: f64 = 0.03;

/// The continuous parameters the refinement moves: all but the yarns' maximum inclination,
/// which the paper's Table 2 leaves fixed.
pub fn default_layout(fit_gain: bool) -> Layout {
    Layout {
        // The widths enter only where the photo shows gaps (stage 9b).
        free: (0..CONTINUOUS_COUNT)
            .filter(|&i| {
                !matches!(
                    CONTINUOUS[i].quantity,
                    Quantity::MaxInclination | Quantity::Width
                )
            })
            .collect(),
        gain: fit_gain,
    }
}

/// Whether weights were trained for this scene, the camera's pixel count aside (the
/// vignette's σ scales with it). Numbers are compared to a relative 1e-9: a scene written
/// back through JSON is the same scene.
pub fn same_scene(a: &Scene, b: &Scene) -> bool {
    let norm = |s: &Scene| {
        let mut s = s.clone();
        let h = s.camera.height as f64;
        s.camera.width = 1;
        s.camera.height = 1;
        s.image.vignette_sigma_px = s.image.vignette_sigma_px.map(|v| v / h);
        serde_json::to_value(&s).expect("scene serialises")
    };
    json_close(&norm(a), &norm(b))
}

/// Whether weights trained on `net` (its views cut from photos of `views.photo_size`) start
/// a fit of a photo of `side` pixels under `scene`, and at what scale their crop is cut:
/// photo pixels per training-photo pixel. The same scene (camera resolution aside) is cut
/// as it was trained. Two flat captures seen straight down differ only in scale (distance
/// and field of view), so the crop is cut where it covers the training crop's millimetres
/// (docs/net.md, "The flat capture's network").
pub fn net_crop_scale(net: &Scene, views: &ViewSpec, scene: &Scene, side: u32) -> Option<f64> {
    if same_scene(net, scene) {
        return Some(side as f64 / views.photo_size as f64);
    }
    if !(looks_straight_down(net) && looks_straight_down(scene)) {
        return None;
    }
    let m_net =
        crate::spectrum::centre_mm_per_px(&photo_scene(net, views.photo_size).prepare().ok()?)?;
    let m_fit = crate::spectrum::centre_mm_per_px(&photo_scene(scene, side).prepare().ok()?)?;
    Some(m_net / m_fit)
}

/// A plane seen along its normal (within 2°), the camera on the plane's axis: a flat capture.
fn looks_straight_down(scene: &Scene) -> bool {
    let Surface::Plane { center, normal, .. } = scene.surface else {
        return false;
    };
    let c = &scene.camera;
    let v: Vec<f64> = (0..3).map(|i| c.position[i] - c.target[i]).collect();
    let n = normal;
    let dot = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
    let (lv, ln) = (
        v.iter().map(|x| x * x).sum::<f64>().sqrt(),
        n.iter().map(|x| x * x).sum::<f64>().sqrt(),
    );
    let off_axis = (0..3)
        .map(|i| (c.target[i] - center[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    lv > 0.0
        && ln > 0.0
        && (dot / (lv * ln)).abs() > 2f64.to_radians().cos()
        && off_axis < 1e-3 * lv
}

fn json_close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1e-12)
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(a, b)| json_close(a, b))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, v)| y.get(k).is_some_and(|w| json_close(v, w)))
        }
        _ => a == b,
    }
}

/// The scene with the sample turned by `extra_deg` more.
pub fn with_rotation(scene: &Scene, extra_deg: f64) -> Scene {
    let mut s = scene.clone();
    let (Surface::Cylinder { rotation_deg, .. } | Surface::Plane { rotation_deg, .. }) =
        &mut s.surface;
    *rotation_deg += extra_deg;
    s
}

/// Timings, warnings and progress of one fit, shared by the stages.
struct Log<'a> {
    progress: Option<OnProgress<'a>>,
    timings: Timings,
    warnings: Vec<String>,
}

impl Log<'_> {
    fn say(&self, stage: &'static str, candidate: Option<&str>, evaluations: usize, loss: f64) {
        if let Some(f) = self.progress {
            f(&Progress {
                stage,
                candidate: candidate.map(str::to_string),
                evaluations,
                loss,
            });
        }
    }
    fn warn(&mut self, w: impl Into<String>) {
        let w = w.into();
        if !self.warnings.contains(&w) {
            self.warnings.push(w);
        }
    }
}

/// Time `f` into one of the report's timing slots.
fn timed<T>(log: &mut Log, slot: fn(&mut Timings) -> &mut f64, f: impl FnOnce(&mut Log) -> T) -> T {
    let t = Instant::now();
    let out = f(log);
    *slot(&mut log.timings) += t.elapsed().as_secs_f64();
    out
}

/// A start of the refinement: parameters, and FabricNet's probability for their pattern.
#[derive(Clone)]
struct Start {
    params: FabricParams,
    probability: Option<f64>,
    spectrum: Option<DensityEstimate>,
}

/// Estimated turns of more than this many degrees are checked by fitting the sample
/// unturned as well ([`fit`]). The spectrum's rotation estimate lines the strongest peaks
/// up in rows and columns, and a sheared lattice lines up too: on the 60 held-out renders
/// (none turned) it turned three by 15–40°, a satin and a twill of unequal densities, each
/// a failed fit, while every turn of the real development photos whose yarn lattice was
/// found is within [`LATTICE_ROTATION_LIMIT_DEG`] (docs/results.md, "A turn checked").
pub const TURN_CHECK_MIN_DEG: f64 = LATTICE_ROTATION_LIMIT_DEG;

/// Fit one photo under `scene` (the scene as the user gave it). Where the spectrum
/// estimates a turn of the sample beyond [`TURN_CHECK_MIN_DEG`], the sample is fitted
/// unturned too, and the lower final loss decides; the report's `rotation.checked` has
/// both losses.
pub fn fit(photo: &Photo, scene: &Scene, opts: &FitOptions) -> Result<FitResult> {
    let t_all = Instant::now();
    let turned = fit_at_turn(photo, scene, opts)?;
    let Some(rotation) = turned
        .report
        .rotation
        .clone()
        .filter(|r| r.applied && !r.given && r.estimated_deg.abs() > TURN_CHECK_MIN_DEG)
    else {
        return Ok(turned);
    };
    // The second fit's progress says which it is.
    let outer = opts.progress;
    let unturned_progress = move |p: &Progress| {
        if let Some(f) = outer {
            let candidate = match &p.candidate {
                Some(c) => format!("unturned, {c}"),
                None => "unturned".to_string(),
            };
            f(&Progress {
                candidate: Some(candidate),
                ..p.clone()
            });
        }
    };
    let unturned_opts = FitOptions {
        rotation_deg: Some(0.0),
        progress: Some(&unturned_progress),
        hold: opts.hold.clone(),
        pattern: opts.pattern.clone(),
        weave_draft: opts.weave_draft.clone(),
        ..*opts
    };
    let unturned = match fit_at_turn(photo, scene, &unturned_opts) {
        Ok(u) => u,
        Err(e) => {
            let mut turned = turned;
            turned.report.warnings.push(format!(
                "the estimated turn of {:.1}° could not be checked unturned: {e}",
                rotation.estimated_deg
            ));
            return Ok(turned);
        }
    };
    let (turned_loss, unturned_loss) = (turned.report.loss.total, unturned.report.loss.total);
    let kept = turned_loss <= unturned_loss;
    let (mut out, other) = if kept {
        (turned, unturned)
    } else {
        (unturned, turned)
    };
    out.report.rotation = Some(RotationInfo {
        applied: kept,
        checked: Some(crate::report::TurnCheck {
            turned_loss,
            unturned_loss,
            kept,
        }),
        ..rotation
    });
    out.report.timings.turn_check_s = other.report.timings.total_s;
    out.report.timings.total_s = t_all.elapsed().as_secs_f64();
    Ok(out)
}

/// [`fit`] at the turn given in `opts` or estimated from the photo, unchecked.
fn fit_at_turn(photo: &Photo, scene: &Scene, opts: &FitOptions) -> Result<FitResult> {
    let t_all = Instant::now();
    let mut plan = opts.budget.plan();
    if let Some(i) = opts.iterations {
        plan.iterations = i;
    }
    if let Some(w) = opts.texture_weight {
        plan.loss.texture_weight = w;
    }
    let mut log = Log {
        progress: opts.progress,
        timings: Timings::default(),
        warnings: Vec::new(),
    };

    let (registered, registration) = timed(
        &mut log,
        |t| &mut t.register_s,
        |log| register_camera(photo, scene, log),
    )?;
    let (fit_scene, rotation, marginals) = timed(
        &mut log,
        |t| &mut t.spectrum_s,
        |_| {
            // A lattice found on the photo's axes bounds the turn (`yarn_lattice.rs`).
            let limit = if opts.lattice_densities.is_some() {
                LATTICE_ROTATION_LIMIT_DEG
            } else {
                45.0
            };
            sample_rotation(photo, &registered, opts.rotation_deg, limit)
        },
    )?;
    let (mut starts, start_info) = timed(
        &mut log,
        |t| &mut t.start_s,
        |log| make_starts(photo, scene, opts, &plan, log),
    )?;
    let mut fit_scene = fit_scene;
    let vignette_sigma_px = timed(
        &mut log,
        |t| &mut t.start_s,
        |_| flat_vignette(photo, &fit_scene, &starts[0].params, opts.seed),
    )?;
    fit_scene.image.vignette_sigma_px = fit_scene.image.vignette_sigma_px.or(vignette_sigma_px);
    let ps = fit_scene.prepare()?;

    let objective = Objective::new(photo, &ps, plan.loss, &starts[0].params, opts.seed)?;
    if objective.mask_len() < 16 {
        return Err(FitError::Invalid(
            "the scene shows almost no fabric at this photo's framing".into(),
        ));
    }
    let mut layout = default_layout(opts.fit_gain);
    layout.free.retain(|i| !opts.hold.iter().any(|h| h.0 == *i));
    let from_net = start_info.source == "fabricnet";
    for s in starts.iter_mut() {
        if !from_net {
            colour_from_photo(&objective, &mut s.params);
        }
        for &(i, v) in &opts.hold {
            CONTINUOUS[i].set(&mut s.params, v);
        }
    }

    let measures = timed(
        &mut log,
        |t| &mut t.spectrum_s,
        |log| {
            let mut m = StartMeasures::new(photo, &ps, marginals, &opts.hold, from_net, log);
            if opts.lattice_densities.is_some() {
                // The lattice measured the yarn pitch itself: no octave to choose.
                m.wide = LATTICE_SPAN;
                m.octaves = false;
            }
            m
        },
    );
    // FabricNet's order stands, and each candidate is measured only when it is refined
    // (one may be pruned first, stage 6); without it every start is measured and the ones
    // that explain the photo best are kept.
    let order = if from_net {
        starts.truncate(plan.candidates.max(2).min(starts.len()));
        (0..starts.len()).collect()
    } else {
        for s in starts.iter_mut() {
            measures.apply(&objective, &layout, s, &opts.hold, &mut log);
        }
        keep_candidates(&objective, &layout, &starts, plan.candidates)
    };
    let first_start = starts[0].params.clone();
    // Each candidate's start, for the texture restarts' start at high relief.
    let start_params: Vec<FabricParams> = starts.iter().map(|s| s.params.clone()).collect();
    let mut objective = objective;
    let (results, mut crop_alignment) = refine_candidates(
        &mut objective,
        &layout,
        &measures,
        starts,
        order,
        !from_net,
        opts,
        &plan,
        &mut log,
    )?;
    let (chosen, candidates) = choose(results, opts.no_refine);
    let state = FitState {
        scene: fit_scene,
        objective,
        chosen,
        registration: None,
    };
    let state = if plan.reregister && !opts.no_refine && registration.found {
        timed(
            &mut log,
            |t| &mut t.register_s,
            |log| {
                register_again(
                    photo,
                    scene,
                    &registration,
                    &rotation,
                    state,
                    &layout,
                    opts,
                    &plan,
                    &mut crop_alignment,
                    log,
                )
            },
        )?
    } else {
        state
    };
    let FitState {
        scene: fit_scene,
        objective,
        chosen,
        registration: registration_again,
    } = state;
    let (chosen, restarts) = timed(
        &mut log,
        |t| &mut t.texture_restarts_s,
        |log| {
            let start = start_params
                .iter()
                .find(|p| p.pattern == chosen.params.pattern)
                .unwrap_or(&first_start);
            texture_restarts(&objective, &layout, chosen, Some(start), opts, &plan, log)
        },
    )?;
    let (chosen, draft) = if opts.no_refine || opts.pattern.is_some() || !plan.read_draft {
        (chosen, None)
    } else {
        let (c, d) = timed(
            &mut log,
            |t| &mut t.draft_s,
            |log| {
                draft_candidate(
                    photo, &fit_scene, &objective, &layout, chosen, opts, &plan, log,
                )
            },
        )?;
        (c, Some(d))
    };

    let (fit_scene, objective, chosen, lattice_phase) = if opts.no_refine || !plan.lattice_phase {
        (fit_scene, objective, chosen, None)
    } else {
        let (s, o, c, r) = timed(
            &mut log,
            |t| &mut t.lattice_phase_s,
            |log| {
                lattice_phase_stage(
                    photo,
                    fit_scene,
                    objective,
                    &layout,
                    chosen,
                    opts,
                    &plan,
                    &mut crop_alignment,
                    log,
                )
            },
        )?;
        (s, o, c, Some(r))
    };

    let held_given: Vec<Held> = opts
        .hold
        .iter()
        .map(|&(i, value)| Held {
            name: CONTINUOUS[i].name.to_string(),
            value,
            reason: "given".into(),
        })
        .collect();
    let (chosen, mut held, uncertainty) = if opts.no_refine {
        (chosen, Vec::new(), None)
    } else {
        timed(
            &mut log,
            |t| &mut t.uncertainty_s,
            |log| hold_unconstrained(&objective, &layout, chosen, opts, &plan, log),
        )?
    };
    held.splice(0..0, held_given);
    for w in &chosen.warnings {
        log.warn(w.clone());
    }

    let (quality_before, renders) = timed(
        &mut log,
        |t| &mut t.quality_s,
        |_| quality_at(photo, &fit_scene, &chosen, opts.seed),
    )?;
    let one_colour = chosen.clone();
    let (chosen, colour_orders, measured) = colour_orders_stage(
        photo,
        &fit_scene,
        &objective,
        &layout,
        chosen,
        (quality_before, renders),
        opts,
        &plan,
        &mut log,
    )?;
    let again = phase_with_orders(
        photo,
        fit_scene,
        objective,
        &layout,
        (&one_colour, chosen),
        measured,
        (colour_orders.as_ref(), lattice_phase.as_ref()),
        opts,
        &plan,
        &mut crop_alignment,
        &mut log,
    )?;
    let (fit_scene, objective, chosen, measured) =
        (again.scene, again.objective, again.chosen, again.measured);
    let lattice_phase_again = again.phase;
    let colour_orders = again.orders.or(colour_orders);
    let (chosen, gaps, (mut quality, renders)) = gaps_stage(
        photo,
        &fit_scene,
        &objective,
        &layout,
        chosen,
        measured,
        &first_start,
        opts,
        &plan,
        &mut log,
    )?;
    let (chosen, gain_moved) = if opts.no_refine || holds_an_albedo(&opts.hold) {
        (chosen, None)
    } else {
        gain_at_prior(&objective, &layout, chosen, &mut log)?
    };
    let uncertainty = match (uncertainty, gain_moved) {
        (Some(u), Some([from, to])) => Some(crate::exposure::rescaled(u, from / to)),
        (u, _) => u,
    };
    let out_scene = output_scene(&fit_scene, chosen.gain);

    let truth = match opts.truth {
        Some(t) => Some(timed(
            &mut log,
            |t| &mut t.truth_s,
            |_| check_truth(&objective, &chosen, t, opts),
        )?),
        None => None,
    };

    if let Some(w) = &quality.warning {
        log.warn(w.clone());
    }
    let at_bound = densities_at_bound(&chosen.params, &opts.hold);
    if !at_bound.is_empty() {
        // A density at its bound is the optimiser pushing against a wall, not a measurement.
        quality.poor = true;
        quality.lattice_found = false;
        log.warn(format!(
            "the yarn lattice was not found: {} at the bound of the accepted range; the densities \
             and the weave are not measured (check lattice.png; a sharper or closer photo, or \
             --hold with a density you know, helps)",
            at_bound.join(" and ")
        ));
    }
    log.timings.total_s = t_all.elapsed().as_secs_f64();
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
            vignette_sigma_px,
            photo_side: photo.side,
            budget: opts.budget,
            method: opts.method,
            plan,
            registration,
            registration_again,
            crop_alignment,
            rotation,
            start: start_info,
            candidates,
            draft,
            texture_restarts: restarts,
            lattice_phase,
            lattice_phase_again,
            gain_at_prior: gain_moved,
            colour_orders,
            gaps,
            pattern: params.pattern.name().to_string(),
            gain: chosen.gain,
            loss: chosen.terms,
            quality,
            uncertainty,
            held,
            truth,
            timings: log.timings,
            warnings: log.warnings,
        },
        params,
        scene: out_scene,
        renders,
    })
}

/// Stage 1: the camera, registered on the photo (a cylinder's silhouette; a plane keeps the
/// scene's camera).
fn register_camera(photo: &Photo, scene: &Scene, log: &mut Log) -> Result<(Scene, Registration)> {
    log.say("register", None, 0, f64::NAN);
    let nominal = photo_scene(scene, photo.side);
    nominal.prepare()?;
    let (registered, registration) = register(photo, &nominal);
    if let Some(w) = &registration.warning {
        if matches!(scene.surface, Surface::Cylinder { .. }) {
            log.warn(w.clone());
        }
    }
    Ok((registered, registration))
}

/// The camera registered again only where it moves by more than this (a density changes
/// by about 1 % per millimetre at the scene's 100 mm).
pub const REGISTER_AGAIN_MIN_MM: f64 = 0.02;

/// Where the fit stands after the candidates: its scene, objective and answer, and the
/// camera registered again where stage 7a moved it.
struct FitState {
    scene: Scene,
    objective: Objective,
    chosen: Refined,
    registration: Option<Registration>,
}

/// Stage 7a: the camera registered again, with the chosen answer as the edge templates'
/// fabric. The first registration's grey template does not darken toward the limb as the
/// photo's fabric does, which moved the camera by −0.19 … +0.60 mm on the held-out renders
/// (whose camera is the nominal one) and every density with it; with the answer's fabric
/// the move was under 0.1 mm (docs/results.md, "registered again"). Where the camera moves
/// by more than [`REGISTER_AGAIN_MIN_MM`] and the answer's silhouette points lie closer to
/// the solved silhouette than the grey template's did, the fit goes on in the new scene
/// (the rotation kept), the densities scaled by the distances' ratio (at the scene's
/// centre, the photo's yarn pitch in pixels is fixed). Elsewhere `state` comes back as it
/// was.
#[allow(clippy::too_many_arguments)]
fn register_again(
    photo: &Photo,
    scene: &Scene,
    first: &Registration,
    rotation: &Option<RotationInfo>,
    state: FitState,
    layout: &Layout,
    opts: &FitOptions,
    plan: &Plan,
    crop_alignment: &mut Option<CropAlignment>,
    log: &mut Log,
) -> Result<FitState> {
    log.say("register", Some("again"), 0, f64::NAN);
    let nominal = photo_scene(scene, photo.side);
    let (registered, again) = register_with(photo, &nominal, &state.chosen.params);
    // The answer's template must explain the silhouette better than the grey one did: where
    // the answer is wrong, so is its limb (two held-out fits, their edge RMS 1.4–2.8× the
    // first's).
    if !again.found
        || !(again.edge_rms_px < first.edge_rms_px)
        || (again.distance_mm - first.distance_mm).abs() <= REGISTER_AGAIN_MIN_MM
    {
        return Ok(state);
    }
    let FitState {
        objective, chosen, ..
    } = state;
    // One objective at a time (its views' cached geometry is most of the fit's memory).
    drop(objective);
    let deg = rotation
        .as_ref()
        .filter(|r| r.applied)
        .map(|r| r.estimated_deg);
    let fit_scene = match deg {
        Some(d) => with_rotation(&registered, d),
        None => registered,
    };
    let ratio = first.distance_mm / again.distance_mm;
    let p = &chosen.params;
    let start = with_free_densities(
        p,
        [p.warp.density * ratio, p.weft.density * ratio],
        &opts.hold,
    );
    let (objective, alignment) = objective_in(
        photo,
        &fit_scene,
        p,
        &start,
        &chosen,
        plan,
        opts.seed,
        *crop_alignment,
        log,
    )?;
    *crop_alignment = alignment;
    // Evaluated there, not refined: the restarts, the draft's lattice and the holds' polish
    // (where a hold moves the point) follow; four more steps here moved the held-out
    // results by nothing the 20 photos can tell (docs/results.md) and cost 0.5 s.
    let at = refine(
        &objective,
        layout,
        &start,
        chosen.gain,
        opts.method,
        0,
        None,
    )?;
    let refined = continued(&chosen, at);
    Ok(FitState {
        scene: fit_scene,
        objective,
        chosen: refined,
        registration: Some(again),
    })
}

/// The answer's loss may rise by at most this fraction at the densities and camera of the
/// lattice's phase: a larger rise means the crops lined up on something else. The loss
/// hardly sees a density's last tenths of a percent and its texture term moves with a
/// fifth of a pixel of camera (docs/results.md): at 2 % it turned away the phase's
/// densities on 7 of 60 held-out photos, each within 0.04 % of the truth (the loss rose by
/// 2–20 %; the answer's were 0.1–1.7 % off).
pub const LATTICE_PHASE_LOSS_TOLERANCE: f64 = 0.25;

/// Gauss–Newton iterations of the other parameters at the lattice phase's densities.
const LATTICE_PHASE_POLISH_ITERATIONS: u64 = 4;

/// Stage 7c: the densities and the camera's distance from the yarn lattice's phase across
/// the photo (`lattice_phase.rs`, docs/fit.md §5f). Neither term of the loss sees where a
/// yarn lies, so a density was pinned to a few tenths of a percent, and a camera off by a
/// tenth of a millimetre took every density with it; in a view other than the capture's
/// that moved the yarns far from the centre (docs/results.md, "where the novel-view error
/// comes from"). Where the crops line up and the loss does not rise by more than
/// [`LATTICE_PHASE_LOSS_TOLERANCE`], the fit goes on in the moved camera with those
/// densities; a density given by `--hold` keeps the stage out.
#[allow(clippy::too_many_arguments)]
fn lattice_phase_stage(
    photo: &Photo,
    fit_scene: Scene,
    objective: Objective,
    layout: &Layout,
    chosen: Refined,
    opts: &FitOptions,
    plan: &Plan,
    crop_alignment: &mut Option<CropAlignment>,
    log: &mut Log,
) -> Result<(Scene, Objective, Refined, LatticePhaseReport)> {
    log.say("lattice phase", None, 0, f64::NAN);
    let p = &chosen.params;
    let mut report = LatticePhaseReport {
        found: None,
        densities_before: [p.warp.density, p.weft.density],
        loss_before: chosen.terms.total,
        loss_after: f64::NAN,
        adopted: false,
    };
    let holds_density = opts
        .hold
        .iter()
        .any(|h| matches!(CONTINUOUS[h.0].quantity, Quantity::Density));
    if holds_density {
        return Ok((fit_scene, objective, chosen, report));
    }
    let mut bare = fit_scene.clone();
    let clamp = bare.image.clamp.take();
    report.found =
        match crate::lattice_phase::phase_fit(photo, &bare, clamp, p, chosen.gain, opts.seed) {
            Ok(found) => found,
            Err(e) => {
                // The stage only checks the answer: its failure leaves the answer as it was.
                log.warn(format!(
                    "the lattice's phase could not be read ({e}): the densities stay"
                ));
                None
            }
        };
    let Some(found) = report.found.clone() else {
        return Ok((fit_scene, objective, chosen, report));
    };
    let (scene, moved, alignment, at) = at_phase(
        photo,
        &fit_scene,
        &found,
        &chosen,
        layout,
        opts,
        plan,
        *crop_alignment,
        log,
    )?;
    report.loss_after = at.terms.total;
    if !(at.terms.total <= chosen.terms.total * (1.0 + LATTICE_PHASE_LOSS_TOLERANCE)) {
        return Ok((fit_scene, objective, chosen, report));
    }
    report.adopted = true;
    *crop_alignment = alignment;
    drop(objective);
    Ok((scene, moved, continued(&chosen, at), report))
}

/// `chosen` at the lattice's phase `found`: the scene with the camera moved, its objective
/// (the crop lined up again where the plan lines crops up) and the crop alignment to report,
/// and `chosen` at the phase's densities after a short polish with the densities held.
#[allow(clippy::too_many_arguments)]
fn at_phase(
    photo: &Photo,
    fit_scene: &Scene,
    found: &crate::lattice_phase::PhaseFit,
    chosen: &Refined,
    layout: &Layout,
    opts: &FitOptions,
    plan: &Plan,
    crop_alignment: Option<CropAlignment>,
    log: &mut Log,
) -> Result<(Scene, Objective, Option<CropAlignment>, Refined)> {
    let scene = moved_camera(
        fit_scene,
        found.distance_change_mm,
        found.sideways_change_mm,
        0.0,
    );
    let start = with_free_densities(&chosen.params, found.densities, &opts.hold);
    // Unlike the registration's, the phase may not be taken, so the old objective stays
    // until it is decided: two objectives at once, 284 MB peak on held-out photo 2 against
    // 269 MB before (docs/results.md).
    let (moved, alignment) = objective_in(
        photo,
        &scene,
        &start,
        &start,
        chosen,
        plan,
        opts.seed,
        crop_alignment,
        log,
    )?;
    // The other parameters had made up for the old densities: a short polish with the
    // densities held lets them go back. The gain is held too: albedos and gain trade
    // freely, and with it free the gain drifted to 0.89 on a held-out render of gain 1,
    // every albedo 11 % too bright (docs/results.md).
    let polished = Layout {
        gain: false,
        ..without_densities(layout)
    };
    let at = refine(
        &moved,
        &polished,
        &start,
        chosen.gain,
        opts.method,
        LATTICE_PHASE_POLISH_ITERATIONS,
        None,
    )?;
    Ok((scene, moved, alignment, at))
}

/// `layout` without the densities.
fn without_densities(layout: &Layout) -> Layout {
    Layout {
        free: layout
            .free
            .iter()
            .copied()
            .filter(|&i| !matches!(CONTINUOUS[i].quantity, Quantity::Density))
            .collect(),
        gain: layout.gain,
    }
}

/// The objective in `scene` (`probe` its coverage render's fabric), its crop lined up at
/// `start` where the plan lines crops up: what a stage that moves the camera goes on with,
/// and the crop alignment to report then (`alignment` where the crop did not move).
#[allow(clippy::too_many_arguments)]
fn objective_in(
    photo: &Photo,
    scene: &Scene,
    probe: &FabricParams,
    start: &FabricParams,
    chosen: &Refined,
    plan: &Plan,
    seed: u64,
    alignment: Option<CropAlignment>,
    log: &mut Log,
) -> Result<(Objective, Option<CropAlignment>)> {
    let ps = scene.prepare()?;
    let mut objective = Objective::new(photo, &ps, plan.loss, probe, seed)?;
    let mut alignment = alignment;
    if plan.align_crop {
        let lined_up = Refined {
            params: start.clone(),
            ..chosen.clone()
        };
        alignment = align_crop_at(&mut objective, &lined_up, log)?.or(alignment);
    }
    Ok((objective, alignment))
}

/// `at`, a run that went on from `chosen`, with `chosen`'s iterations, both runs'
/// evaluations and both runs' warnings.
fn continued(chosen: &Refined, at: Refined) -> Refined {
    Refined {
        iterations: chosen.iterations,
        evaluations: chosen.evaluations + at.evaluations,
        warnings: [chosen.warnings.clone(), at.warnings].concat(),
        ..at
    }
}

/// The model's texture crop lined up with the photo's pixels at `at` ([`crate::crop_align`]):
/// before the candidates' tails (stage 5), at the best head, and again in the camera
/// registered again (stage 7a). The texture's band energies move with a fifth of a pixel of
/// camera where a glint aliases or a coarse repeat leaks through the window, and the
/// silhouette leaves the camera that far off: at the registered camera the truth's loss was
/// 3× the answer's on held-out photo 0, lined up 0.7× (docs/results.md, "the crop lined
/// up"). Where the render does not resemble the photo's crop pixel for pixel (a wrong
/// lattice; a real fabric whose yarns lie elsewhere) the crop stays.
fn align_crop_at(
    objective: &mut Objective,
    at: &Refined,
    log: &mut Log,
) -> Result<Option<CropAlignment>> {
    let t = Instant::now();
    log.say("line up the crop", None, 0, f64::NAN);
    let found = objective.align_crop(&at.params, at.gain)?;
    log.timings.register_s += t.elapsed().as_secs_f64();
    Ok(found.map(|o| CropAlignment {
        offset_px: o.offset,
        correlation: o.correlation,
        correlation_at_zero: o.correlation_at_zero,
        moved: o.worth_moving(),
    }))
}

/// Stage 2: the sample's rotation, given or from the spectrum of the centre. An estimate is
/// applied only when it is clear and non-trivial: a lattice that lines up much better.
/// Where the scene stays unrotated, the photo's marginals come back for the spectrum stage
/// (the same patch of the same scene; measured twice, they cost 0.1 s).
fn sample_rotation(
    photo: &Photo,
    registered: &Scene,
    given: Option<f64>,
    limit_deg: f64,
) -> Result<(Scene, Option<RotationInfo>, Option<Marginals>)> {
    if let Some(deg) = given {
        let info = RotationInfo {
            estimated_deg: deg,
            score_ratio: None,
            applied: deg != 0.0,
            given: true,
            checked: None,
        };
        return Ok((with_rotation(registered, deg), Some(info), None));
    }
    let ps = registered.prepare()?;
    let Some(m) = patch_geometry(&ps, 0.0).and_then(|g| photo_marginals(photo, &ps, &g)) else {
        return Ok((registered.clone(), None, None));
    };
    let (deg, ratio) = estimate_rotation_within(&m, limit_deg);
    let applied = deg.abs() >= 0.5 && ratio > 1.5;
    // Unrotated, the spectrum stage measures the same patch of the same scene again.
    let (scene, m) = if applied {
        (with_rotation(registered, deg), None)
    } else {
        (registered.clone(), Some(m))
    };
    let info = RotationInfo {
        estimated_deg: deg,
        score_ratio: Some(ratio),
        applied,
        given: false,
        checked: None,
    };
    Ok((scene, Some(info), m))
}

fn photo_marginals(photo: &Photo, ps: &PreparedScene, g: &PatchGeometry) -> Option<Marginals> {
    measure(ps, g, &|x, y| luminance(photo.bilinear(x, y)) as f64)
}

/// Side of the views the vignetting is measured on: coarse enough to average the yarns away.
const VIGNETTE_SIDE: u32 = 64;
/// A fitted vignette is kept only where it explains this share of the log brightness
/// ratio's variance between photo and render.
const VIGNETTE_MIN_EXPLAINED: f64 = 0.05;

/// Stage 3b: a flat capture's lens falloff, which a phone adds to the flash's (a pinhole
/// renders only the flash's): the photo over the start's render, both area-averaged to 64²,
/// as ln ratio = c − r²/(2σ²) by least squares in r² (r from the centre, photo pixels).
/// `None` where the scene is no flat capture seen straight down or gives its own vignette,
/// where the photo falls off no faster than the render, or where the fit explains under
/// [`VIGNETTE_MIN_EXPLAINED`] of the ratio's variance.
fn flat_vignette(
    photo: &Photo,
    scene: &Scene,
    params: &FabricParams,
    seed: u64,
) -> Result<Option<f64>> {
    if !looks_straight_down(scene) || scene.image.vignette_sigma_px.is_some() {
        return Ok(None);
    }
    let ps = scene.prepare()?;
    let n = VIGNETTE_SIDE.min(photo.side);
    let st = RenderSettings {
        width: n,
        height: n,
        ..RenderSettings::full(&ps, 4, seed ^ 0x716e)
    };
    let img = render(params, &ps, &st, None)?;
    let s = photo.side as f64;
    let ph = photo.area_resample([0.0, 0.0, s, s], n);
    let px = s / n as f64;
    let points: Vec<(f64, f64)> = (0..(n * n) as usize)
        .filter(|&i| img.coverage[i] >= 1.0)
        .filter_map(|i| {
            let (a, b) = (luminance(ph[i]) as f64, luminance(img.rgb[i]) as f64);
            (a > 0.0 && b > 0.0).then(|| {
                let (x, y) = ((i % n as usize) as f64 + 0.5, (i / n as usize) as f64 + 0.5);
                let r2 = ((x - 0.5 * n as f64).powi(2) + (y - 0.5 * n as f64).powi(2)) * px * px;
                (r2, (a / b).ln())
            })
        })
        .collect();
    if points.len() < 64 {
        return Ok(None);
    }
    let (srr, sry, syy) = crate::metrics::centred_moments(&points);
    if srr <= 0.0 || syy <= 0.0 {
        return Ok(None);
    }
    let slope = sry / srr;
    let explained = sry * sry / (srr * syy);
    if slope >= 0.0 || explained < VIGNETTE_MIN_EXPLAINED {
        return Ok(None);
    }
    Ok(Some((-0.5 / slope).sqrt()))
}

/// Stage 3: where the refinement starts. FabricNet's candidates when its weights were
/// trained for this scene, else every pattern at its defaults. A pattern or noise level the
/// user gave replaces the candidates' own.
fn make_starts(
    photo: &Photo,
    scene: &Scene,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<(Vec<Start>, StartInfo)> {
    log.say("start", None, 0, f64::NAN);
    let start = |params: FabricParams, probability: Option<f64>| Start {
        params,
        probability,
        spectrum: None,
    };
    let mut note = None;
    let net = match opts.predictor {
        Some(p) => match net_crop_scale(
            &p.meta.dataset.scene,
            &p.meta.dataset.views,
            scene,
            photo.side,
        ) {
            Some(scale) => Some((p, scale)),
            None => {
                let n = "the weights were trained for another capture: started from the spectrum and image statistics alone";
                log.warn(n);
                note = Some(n.to_string());
                None
            }
        },
        None => {
            note = Some("--no-net: started from the spectrum and image statistics alone".into());
            None
        }
    };
    let in_family = |b: BuiltinPattern| {
        opts.weave_family
            .is_none_or(|f| crate::weave_family::WeaveFamily::of(b) == f)
    };
    let mut starts: Vec<Start> = match net {
        Some((p, scale)) => {
            let (whole, crop) = photo.net_views(&p.meta.dataset.views, p.view_size() as u32, scale);
            let mut c: Vec<Start> = p
                .candidates(&whole, &crop)?
                .into_iter()
                .map(|c| start(c.params, Some(c.probability)))
                .collect();
            // The family the spectrum read stands over the network's pattern (the network
            // keeps the order and the continuous estimate within it).
            if let (Some(f), None) = (opts.weave_family, &opts.pattern) {
                let best = c[0].params.clone();
                c.retain(|s| matches!(s.params.pattern, PatternSpec::Builtin(b) if in_family(b)));
                if c.is_empty() {
                    c = f
                        .builtins()
                        .map(|b| {
                            let mut q = best.clone();
                            q.pattern = PatternSpec::Builtin(b);
                            start(q, None)
                        })
                        .collect();
                }
            }
            c
        }
        None => BuiltinPattern::ALL
            .into_iter()
            .filter(|&b| in_family(b))
            .map(|b| start(FabricParams::defaults(PatternSpec::Builtin(b)), None))
            .collect(),
    };
    if let Some(pattern) = &opts.pattern {
        // FabricNet's continuous estimate for that pattern (or its best one), no prior.
        let i = starts
            .iter()
            .position(|s| &s.params.pattern == pattern)
            .unwrap_or(0);
        let mut s = starts.swap_remove(i);
        s.params.pattern = pattern.clone();
        s.probability = None;
        starts = vec![s];
    } else if net.is_some() {
        starts.truncate(plan.candidates.max(2));
    }
    if let Some(q) = opts.noise_level {
        for s in starts.iter_mut() {
            s.params.noise_level = q;
        }
    }
    if let (Some(d), None) = (&opts.weave_draft, &opts.pattern) {
        // Second and third, so that keeping two candidates keeps the best built-in and the
        // read draft.
        let complement: Vec<Vec<u8>> = d
            .iter()
            .map(|r| r.iter().map(|b| 1 - b).collect())
            .collect();
        for (k, draft) in [d.clone(), complement].into_iter().enumerate() {
            let mut q = starts[0].params.clone();
            q.pattern = PatternSpec::Draft(draft);
            starts.insert((1 + k).min(starts.len()), start(q, None));
        }
    }
    if let Some([warp, weft]) = opts.lattice_densities {
        for s in starts.iter_mut() {
            let r = fabric_model::params::DENSITY_RANGE;
            s.params.warp.density = warp.clamp(r.min, r.max);
            s.params.weft.density = weft.clamp(r.min, r.max);
        }
    }
    let source = if net.is_some() {
        "fabricnet"
    } else {
        "spectrum and image statistics"
    };
    Ok((
        starts,
        StartInfo {
            source: source.into(),
            note,
        },
    ))
}

/// Stage 4: what the photo tells every start, measured once: the spectrum's patch (the
/// photo's marginals, and the model's patch that candidates are rendered on) and the crop's
/// two colour clusters.
struct StartMeasures {
    spectrum: Option<(Marginals, ModelPatch)>,
    colours: Option<([f64; 3], [f64; 3])>,
    /// Densities given by the user (warp, weft): neither measured nor octave-checked.
    held: [bool; 2],
    /// How far the spectrum may move a start's densities: FabricNet's are trusted to ×1.67,
    /// defaults are not (×0.4 to ×3.5).
    wide: (f64, f64),
    /// Whether the 2-D lattice chooses among ×½, ×1 and ×2 per axis (`spectrum::fit_densities`).
    octaves: bool,
    /// The photo's repeat comb: the octave check's further choice, the repeat times its
    /// fundamental (`spectrum::fit_densities`).
    comb: Option<crate::repeat_comb::RepeatComb>,
}

impl StartMeasures {
    /// `marginals`: the photo's, measured already at this scene's patch.
    fn new(
        photo: &Photo,
        ps: &PreparedScene,
        marginals: Option<Marginals>,
        hold: &[(usize, f64)],
        from_net: bool,
        log: &mut Log,
    ) -> Self {
        let held = [System::Warp, System::Weft]
            .map(|y| hold.iter().any(|h| h.0 == index_of(y, Quantity::Density)));
        let spectrum = match patch_geometry(ps, 0.0) {
            None => {
                log.warn("the spectrum could not be measured (the scene's centre shows no fabric): the densities are the start's");
                None
            }
            Some(g) => match (
                marginals.or_else(|| photo_marginals(photo, ps, &g)),
                ModelPatch::new(ps, &g),
            ) {
                (Some(m), Some(model)) => Some((m, model)),
                _ => {
                    log.warn("the spectrum could not be measured at the photo's centre: the densities are the start's");
                    None
                }
            },
        };
        let c = 128u32.min(photo.side);
        let w = crop_window(photo.side, c);
        let pixels: Vec<[f64; 3]> = (w.y0 as u32..w.y1 as u32)
            .flat_map(|y| (w.x0 as u32..w.x1 as u32).map(move |x| (x, y)))
            .map(|(x, y)| photo.at(x, y).map(|v| v as f64))
            .collect();
        let colours = crate::colours::two_colours(&pixels).map(|(a, b, _)| (a, b));
        let wide = if from_net {
            (0.6, 1.0 / 0.6)
        } else {
            (0.4, 3.5)
        };
        let comb = spectrum
            .as_ref()
            .and_then(|(m, _)| crate::repeat_comb::repeat_comb(m));
        Self {
            spectrum,
            colours,
            held,
            wide,
            octaves: true,
            comb,
        }
    }

    /// A start's densities ([`fit_densities`]), then its colours ([`colour_start`]).
    fn apply(
        &self,
        objective: &Objective,
        layout: &Layout,
        start: &mut Start,
        hold: &[(usize, f64)],
        log: &mut Log,
    ) {
        if let Some((m, model)) = &self.spectrum {
            let t = Instant::now();
            start.spectrum = fit_densities(
                &mut start.params,
                model,
                m,
                self.held,
                self.wide,
                self.octaves,
                self.comb.as_ref(),
            );
            log.timings.spectrum_s += t.elapsed().as_secs_f64();
            if start.spectrum.is_none() {
                log.warn(format!(
                    "the spectrum matched no yarn lattice for {}: its densities are the start's",
                    start.params.pattern.name()
                ));
            }
        }
        if let Some(colours) = self.colours {
            let t = Instant::now();
            colour_start(objective, layout, colours, start, hold);
            log.timings.start_s += t.elapsed().as_secs_f64();
        }
    }
}

/// The loss at `p` (gain 1), `f64::MAX` where it cannot be evaluated.
fn loss_at(objective: &Objective, layout: &Layout, p: &FabricParams) -> f64 {
    loss_with_gain(objective, layout, p, 1.0)
}

/// The loss at `p` and `gain` (`f64::MAX` where it cannot be evaluated or is not finite).
fn loss_with_gain(objective: &Objective, layout: &Layout, p: &FabricParams, gain: f64) -> f64 {
    objective
        .evaluate(layout, p, gain, false)
        .map(|e| e.terms.total)
        .ok()
        .filter(|l| l.is_finite())
        .unwrap_or(f64::MAX)
}

/// Stage 4b: the yarn colours. The crop's two colour clusters (`colours::two_colours`), given
/// to warp and weft both ways round and scaled to the photo's mean colour, replace a start's
/// colours where the loss prefers them.
fn colour_start(
    objective: &Objective,
    layout: &Layout,
    (a, b): ([f64; 3], [f64; 3]),
    start: &mut Start,
    hold: &[(usize, f64)],
) {
    let top = a.iter().chain(&b).cloned().fold(1e-9, f64::max);
    let mut best = (
        loss_at(objective, layout, &start.params),
        start.params.clone(),
    );
    for (warp, weft) in [(a, b), (b, a)] {
        let mut q = start.params.clone();
        q.warp.diffuse = warp.map(|v| (0.8 * v / top).clamp(0.02, 0.98));
        q.weft.diffuse = weft.map(|v| (0.8 * v / top).clamp(0.02, 0.98));
        colour_from_photo(objective, &mut q);
        for &(i, v) in hold {
            CONTINUOUS[i].set(&mut q, v);
        }
        let l = loss_at(objective, layout, &q);
        if l < best.0 {
            best = (l, q);
        }
    }
    start.params = best.1;
}

/// `p` with its albedos solved for at its geometry (`albedo.rs`), the held ones kept; `None`
/// where the basis could not be rendered.
fn solved_albedos(
    objective: &Objective,
    p: &FabricParams,
    gain: f64,
    hold: &[(usize, f64)],
) -> Option<FabricParams> {
    let held: Vec<usize> = hold.iter().map(|h| h.0).collect();
    objective.solve_albedos(p, gain, &held).ok()
}

/// Stage 5, without FabricNet: the starts that explain the photo best, best first.
fn keep_candidates(
    objective: &Objective,
    layout: &Layout,
    starts: &[Start],
    count: usize,
) -> Vec<usize> {
    let mut scored: Vec<(usize, f64)> = starts
        .iter()
        .enumerate()
        .map(|(i, s)| (i, loss_at(objective, layout, &s.params)))
        .collect();
    scored.sort_by(|a, b| a.1.total_cmp(&b.1));
    scored.truncate(count.max(2).min(scored.len()));
    scored.into_iter().map(|(i, _)| i).collect()
}

/// A candidate between the two halves of stage 6: its start, and where the noise-level
/// search and the short runs left it (`pruned`: the start itself, not refined).
struct Head {
    start: Start,
    start_loss: f64,
    /// The better track after the short runs ([`refine_head`]), with its name.
    refined: (&'static str, Refined),
    /// The other track, refined to the end beside where it is within
    /// [`SECOND_TRACK_RATIO`].
    second: Option<(&'static str, Refined)>,
    pruned: bool,
    swap: Option<String>,
}

/// The candidate's score against the others: the loss as a negative log-likelihood at
/// temperature [`PATTERN_TEMPERATURE`], FabricNet's probability as the prior.
fn score(loss: f64, probability: Option<f64>) -> f64 {
    loss - PATTERN_TEMPERATURE * log_prior(probability)
}

/// ln of FabricNet's probability for a candidate (floored), 0 without FabricNet.
fn log_prior(probability: Option<f64>) -> f64 {
    probability.map_or(0.0, |p| p.max(1e-6).ln())
}

/// Whether a start can no longer win: even a perfect fit (its prior alone) would score worse
/// than `bar`, a score another candidate has already reached.
fn cannot_win(start: &Start, bar: f64) -> bool {
    score(0.0, start.probability) > bar
}

/// Stages 4–6 for every candidate in `order`, in two halves: the densities and colours
/// ([`StartMeasures::apply`], where not done yet), the noise level and the short runs
/// ([`refine_head`]); then the full refinement and the polish ([`refine_tail`]). A candidate
/// that cannot win against a score another has reached ([`cannot_win`]) is not refined
/// further: the refinement only lowers a loss, so it could not have been chosen ([`choose`]),
/// and the choice is the one the full refinement of every candidate would make. Most photos
/// refine one candidate (FabricNet's second had half of a fit's time, docs/results.md).
#[allow(clippy::too_many_arguments)]
fn refine_candidates(
    objective: &mut Objective,
    layout: &Layout,
    measures: &StartMeasures,
    starts: Vec<Start>,
    order: Vec<usize>,
    measured: bool,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<(Vec<(Refined, CandidateReport)>, Option<CropAlignment>)> {
    let mut slots: Vec<Option<Start>> = starts.into_iter().map(Some).collect();
    let mut heads: Vec<Head> = Vec::new();
    let bar = |heads: &[Head]| {
        heads
            .iter()
            .filter(|h| !h.pruned)
            .map(|h| score(h.refined.1.terms.total, h.start.probability))
            .fold(f64::INFINITY, f64::min)
    };
    for i in order {
        let mut start = slots[i].take().expect("each candidate once");
        let pruned = !opts.no_refine && cannot_win(&start, bar(&heads));
        let (start_loss, refined, second, swap) = if pruned {
            let at_start = refine(
                objective,
                &without_gain(layout),
                &start.params,
                1.0,
                opts.method,
                0,
                None,
            )?;
            (
                at_start.terms.total,
                (TRACK_AS_THEY_CAME, at_start),
                None,
                None,
            )
        } else {
            if !measured {
                measures.apply(objective, layout, &mut start, &opts.hold, log);
            }
            let start_loss = loss_at(objective, layout, &start.params);
            let mut tracks = refine_head(objective, layout, &start, start_loss, opts, plan, log)?;
            let (track, head) = tracks.remove(0);
            let (head, swap) = if opts.no_refine {
                (head, None)
            } else {
                timed(
                    log,
                    |t| &mut t.swap_s,
                    |_| swap_restarts(objective, layout, head, &opts.hold, opts.method, plan),
                )?
            };
            (start_loss, (track, head), tracks.pop(), swap)
        };
        heads.push(Head {
            start,
            start_loss,
            refined,
            second,
            pruned,
            swap,
        });
    }
    let bar = bar(&heads);
    let alignment = if plan.align_crop && !opts.no_refine {
        let best = heads
            .iter()
            .filter(|h| !h.pruned)
            .min_by(|a, b| a.refined.1.terms.total.total_cmp(&b.refined.1.terms.total));
        match best {
            Some(h) => align_crop_at(objective, &h.refined.1, log)?,
            None => None,
        }
    } else {
        None
    };
    let objective = &*objective;
    let mut out = Vec::new();
    for mut h in heads {
        h.pruned |= !opts.no_refine && cannot_win(&h.start, bar);
        let (track, refined) = h.refined;
        let (track, r) = if opts.no_refine || h.pruned {
            (track, refined)
        } else {
            let first_head = refined.terms.total;
            let name = h.start.params.pattern.name().to_string();
            let first = refine_tail(objective, layout, &name, refined, opts, plan, log)?;
            match h.second {
                None => (track, first),
                Some((_, second)) if second.terms.total > SECOND_TRACK_RATIO * first_head => {
                    (track, at_point(&second, &first, first.clone()))
                }
                Some((other_track, second)) => {
                    let other = refine_tail(objective, layout, &name, second, opts, plan, log)?;
                    if other.terms.total < first.terms.total {
                        h.swap = None;
                        (other_track, at_point(&first, &other, other.clone()))
                    } else {
                        (track, at_point(&other, &first, first.clone()))
                    }
                }
            }
        };
        let report = CandidateReport {
            pattern: h.start.params.pattern.name().to_string(),
            probability: h.start.probability,
            spectrum: h.start.spectrum.clone(),
            start_loss: h.start_loss,
            final_loss: r.terms,
            noise_level: r.params.noise_level,
            iterations: r.iterations,
            evaluations: r.evaluations,
            pruned: h.pruned,
            swap: h.swap,
            track: track.to_string(),
        };
        out.push((r, report));
    }
    Ok((out, alignment))
}

/// A progress callback for the refinement of `name`.
fn refine_progress<'a>(log: &Log<'a>, name: &'a str) -> impl Fn(usize, f64) + 'a {
    let progress = log.progress;
    move |n: usize, l: f64| {
        if let Some(f) = progress {
            f(&Progress {
                stage: "refine",
                candidate: Some(name.to_string()),
                evaluations: n,
                loss: l,
            });
        }
    }
}

/// The refinement holds the gain at the scene's calibration (1) and only the polish frees
/// it: fitted from the start, the gain drifted to 1.1–1.6 with darker albedos on most
/// held-out photos, a trap the polish does not leave (docs/fit.md §5).
fn without_gain(layout: &Layout) -> Layout {
    Layout {
        gain: false,
        ..layout.clone()
    }
}

/// Stage 6a: the noise level Q chosen at the start's parameters (unless given), and short
/// runs at it (and, with `Plan::start_at_own_level`, at FabricNet's): FabricNet's Q is
/// often 3–5 off, and
/// the refinement adapts the other parameters to the Q it starts at, after which no search
/// at the refined parameters finds the truth's Q again; the start's parameters are adapted
/// to no Q (docs/fit.md §5). With `--no-refine`, the start itself.
///
/// Two tracks come out: the start's colours as they came at the Q chosen at them, and,
/// where they fit the start better, its albedos solved at their best Q. Short runs
/// do not tell which basin is deeper (on the bundled sample the solved track led after
/// them and ended at 3× the other's loss), so both are refined to the end unless the second
/// is beyond [`SECOND_TRACK_RATIO`] ([`refine_candidates`]); the better after the short
/// runs comes first.
fn refine_head(
    objective: &Objective,
    layout: &Layout,
    start: &Start,
    start_loss: f64,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<Vec<(&'static str, Refined)>> {
    let layout = &without_gain(layout);
    let searched =
        opts.noise_level.is_none() && !opts.no_refine && !plan.start_noise_grid.is_empty();
    let levels = if searched {
        search_start_noise_level(
            objective,
            layout,
            &start.params,
            start_loss,
            &plan.start_noise_grid,
            &opts.hold,
            log,
        )?
    } else {
        StartLevels {
            as_they_came: start.params.clone(),
            solved: None,
        }
    };
    let at_start = refine(
        objective,
        layout,
        &levels.as_they_came,
        1.0,
        opts.method,
        0,
        None,
    )?;
    if opts.no_refine {
        return Ok(vec![(TRACK_AS_THEY_CAME, at_start)]);
    }
    if opts.noise_level.is_some() {
        // Q given: no grid and no short runs, but the solved colours still make a track.
        let mut tracks = vec![(TRACK_AS_THEY_CAME, at_start)];
        if let Some(solved) = solved_albedos(objective, &start.params, 1.0, &opts.hold) {
            let at = refine(objective, layout, &solved, 1.0, opts.method, 0, None)?;
            if at.terms.total < tracks[0].1.terms.total {
                tracks.insert(0, (TRACK_SOLVED, at));
            }
        }
        return Ok(tracks);
    }
    // The start as it came at the plan's fixed levels (and, with `start_at_own_level`, at
    // FabricNet's Q) runs beside the level the grid chose.
    let own = plan.start_at_own_level.then_some(start.params.noise_level);
    let others: Vec<FabricParams> = plan
        .start_noise_levels
        .iter()
        .map(|&q| q as i64)
        .chain(own)
        .map(|q| FabricParams {
            noise_level: q,
            ..start.params.clone()
        })
        .collect();
    let t = Instant::now();
    // The two tracks' short runs side by side: each is a chain of small renders that keeps
    // two cores only partly busy.
    let (runs, solved_runs) = rayon::join(
        || noise_level_runs(objective, layout, at_start, &others, opts.method, plan),
        || {
            levels
                .solved
                .as_ref()
                .map(|solved| {
                    let at = refine(objective, layout, solved, 1.0, opts.method, 0, None)?;
                    noise_level_runs(objective, layout, at, &[], opts.method, plan)
                })
                .transpose()
        },
    );
    let mut tracks = vec![(TRACK_AS_THEY_CAME, runs?)];
    if let Some(runs) = solved_runs? {
        tracks.push((TRACK_SOLVED, runs));
    }
    log.timings.noise_search_s += t.elapsed().as_secs_f64();
    tracks.sort_by(|a, b| a.1.terms.total.total_cmp(&b.1.terms.total));
    Ok(tracks)
}

/// How many of the swapped variants (the lowest losses) get short runs of their own: on the
/// held-out set two (the second won on 4 of 20, by little) cost 0.7 s more per fit for a
/// median novel-view error of 5.2 % against 5.7 % (docs/results.md).
pub const SWAP_RUNS: usize = 1;

/// Stage 6a′: the short runs' answer with warp and weft appearance exchanged (`swaps`), and
/// with its albedos solved for (`albedo.rs`): each variant is evaluated, the [`SWAP_RUNS`]
/// best get short runs of their own, and one replaces the answer where it ends lower. Held
/// parameters stay where they are held.
fn swap_restarts(
    objective: &Objective,
    layout: &Layout,
    head: Refined,
    hold: &[(usize, f64)],
    method: Method,
    plan: &Plan,
) -> Result<(Refined, Option<String>)> {
    let layout = &without_gain(layout);
    let held: Vec<usize> = hold.iter().map(|h| h.0).collect();
    // The albedo-only variants and the solve are judged on one basis at the head's geometry
    // (the clamped loss in closed form); the others by the full loss.
    let basis = objective.albedo_basis(&head.params).ok();
    let judge = |q: &FabricParams, albedos_only: bool| match (&basis, albedos_only) {
        (Some(b), true) => objective.basis_loss(b, q, 1.0),
        _ => loss_at(objective, layout, q),
    };
    let variants: Vec<_> = crate::swaps::variants(&head.params)
        .into_iter()
        .map(|(s, mut q)| {
            for &(i, v) in hold {
                CONTINUOUS[i].set(&mut q, v);
            }
            (s, q)
        })
        .filter(|(_, q)| *q != head.params)
        .collect();
    // Judged side by side (a full loss is two small renders), in the variants' order.
    let mut scored: Vec<(f64, String, FabricParams)> = variants
        .into_par_iter()
        .map(|(s, q)| (judge(&q, s.albedos_only()), s.name(), q))
        .collect();
    if let Some(b) = &basis {
        let q = objective.solve_with(b, &head.params, 1.0, &held);
        if q != head.params {
            scored.push((objective.basis_loss(b, &q, 1.0), "albedos solved".into(), q));
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut best = (head.clone(), None);
    let mut spent = (0, scored.len());
    for (_, swap, q) in scored.into_iter().take(SWAP_RUNS) {
        let r = refine(
            objective,
            layout,
            &q,
            head.gain,
            method,
            plan.start_iterations,
            None,
        )?;
        spent = (spent.0 + r.iterations, spent.1 + r.evaluations);
        if r.terms.total < best.0.terms.total {
            best = (r, Some(swap));
        }
    }
    let (point, swap) = best;
    let mut out = if swap.is_some() {
        at_point(&head, &point, point.clone())
    } else {
        head.clone()
    };
    out.iterations = head.iterations + spent.0;
    out.evaluations = head.evaluations + spent.1;
    Ok((out, swap))
}

/// How many grid variants (the lowest basis losses) get short runs in
/// [`texture_restarts`], beside the density scan's point; the best after them is refined
/// to the end.
pub const GEOMETRY_RUNS: usize = 1;

/// How many of the grid's best variants `report.json` lists (`texture_restarts.grid`).
pub const GRID_REPORTED: usize = 8;

/// The density scan's step ([`density_scan`]), relative.
pub const DENSITY_SCAN_STEP: f64 = 0.01;

/// How many steps of [`DENSITY_SCAN_STEP`] the density scan goes each way (±8 %).
pub const DENSITY_SCAN_STEPS: i32 = 8;

/// Gauss–Newton iterations of the short run from each other noise level in
/// [`texture_restarts`]. Two tell the levels apart as well as four on held-out photos 20,
/// 21 and 39 (the true Q's loss 2.5–4× below the next level's after either) for half the
/// time (docs/results.md, "The noise level restarted").
pub const NOISE_LEVEL_RUN_ITERATIONS: u64 = 2;

/// A point a restart starts from: its loss there, its name for the report, its parameters,
/// and the iterations of its short run.
struct RestartPoint {
    loss: f64,
    name: String,
    params: FabricParams,
    iterations: u64,
}

/// Stage 7a′: where the answer's texture term is above
/// [`crate::texture_restarts::TEXTURE_FLOOR_FACTOR`] times its floor
/// ([`Objective::texture_floor`]: the answer does not explain the photo's texture),
/// restarts from three kinds of other basin: its yarns' roughness and relief moved over a
/// grid, one yarn or both ([`crate::texture_restarts::variants`]), the albedos
/// solved at each variant's geometry and judged on its basis images; its densities scanned
/// a few per cent each way ([`density_scan`]); and, where the texture term is above
/// [`crate::texture_restarts::NOISE_LEVEL_GATE`] too, every other noise level, its albedos
/// solved there ([`noise_level_points`]; unless Q is given); and the candidate's start
/// again at high relief ([`high_relief_start`]; `start`, none in some tests). The
/// [`GEOMETRY_RUNS`] best grid variants, the scan's point, every level and the high start
/// get short runs, the best of those a tail ([`refine_tail`]), the high start one of its
/// own where it is within [`HIGH_RELIEF_RATIO`] of that best, and the lowest tail replaces
/// the answer where its loss ends lower. The pattern stays.
fn texture_restarts(
    objective: &Objective,
    layout: &Layout,
    chosen: Refined,
    start: Option<&FabricParams>,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<(Refined, Option<TextureRestartReport>)> {
    use crate::texture_restarts::TEXTURE_FLOOR_FACTOR;
    if opts.no_refine || !plan.texture_restarts {
        return Ok((chosen, None));
    }
    let floor = objective.texture_floor(&chosen.params, chosen.gain)?;
    if !(chosen.terms.texture > TEXTURE_FLOOR_FACTOR * floor) {
        return Ok((chosen, None));
    }
    log.say("texture restarts", None, 0, chosen.terms.total);
    let held: Vec<usize> = opts.hold.iter().map(|h| h.0).collect();
    let refine_layout = without_gain(layout);
    let (scored, variants) = grid_points(objective, &chosen, &held);
    let mut report = TextureRestartReport {
        texture_before: chosen.terms.texture,
        texture_floor: floor,
        loss_before: chosen.terms.total,
        variants,
        grid: scored
            .iter()
            .take(GRID_REPORTED)
            .map(|(l, n, _)| (n.clone(), *l))
            .collect(),
        runs: Vec::new(),
        continued: None,
        adopted: false,
    };
    let mut starts = restart_points(
        objective,
        &refine_layout,
        &chosen,
        scored,
        &held,
        opts,
        plan,
    );
    // The start at high relief is one more short run beside the others. From relief 2 the
    // basin is many steps away, so after four it still trails (held-out photos 4 and 37:
    // 1.2 and 1.7 times the best short run, whose tail ended 7 and 20 times higher):
    // where it is within [`HIGH_RELIEF_RATIO`] of the best it gets the rest of the
    // refinement's iterations and a tail of its own, and the lower tail stands.
    let high = start
        .and_then(|p| high_relief_start(objective, &refine_layout, &chosen, p, opts, plan, log));
    let high_name = high.as_ref().map(|h| h.name.clone());
    starts.extend(high);
    let mut best: Option<(String, Refined)> = None;
    let mut high_run: Option<Refined> = None;
    let mut spent = (0, 0);
    let runs = short_runs(objective, &refine_layout, &starts, chosen.gain, opts.method);
    for (start, r) in starts.into_iter().zip(runs) {
        let r = r?;
        spent = (spent.0 + r.iterations, spent.1 + r.evaluations);
        report
            .runs
            .push((start.name.clone(), start.loss, r.terms.total));
        if Some(&start.name) == high_name.as_ref() {
            high_run = Some(r);
        } else if best
            .as_ref()
            .is_none_or(|b| r.terms.total < b.1.terms.total)
        {
            best = Some((start.name, r));
        }
    }
    let pattern = chosen.params.pattern.name().to_string();
    let bar = best.as_ref().map_or(f64::INFINITY, |b| b.1.terms.total);
    let mut out = chosen;
    if let Some((name, head)) = best {
        // The continued run's own counts come back with its tail.
        spent = (spent.0 - head.iterations, spent.1 - head.evaluations);
        let tail = refine_tail(objective, layout, &pattern, head, opts, plan, log)?;
        report.continued = Some((name, tail.terms.total));
        out = lower_of(out, tail, &mut report.adopted);
    }
    if let (Some(name), Some(head)) = (high_name, high_run) {
        if head.terms.total < HIGH_RELIEF_RATIO * bar {
            spent = (spent.0 - head.iterations, spent.1 - head.evaluations);
            let tail = high_start_to_the_end(objective, layout, &pattern, head, opts, plan, log)?;
            if tail.terms.total < out.terms.total {
                report.continued = Some((name, tail.terms.total));
            }
            out = lower_of(out, tail, &mut report.adopted);
        }
    }
    out.iterations += spent.0;
    out.evaluations += spent.1;
    Ok((out, Some(report)))
}

/// The short runs' points of [`texture_restarts`] but the high start: the
/// [`GEOMETRY_RUNS`] best of the grid's `scored` variants, the density scan's point and,
/// where the texture term is above [`crate::texture_restarts::NOISE_LEVEL_GATE`] and Q is
/// not given, every other noise level.
fn restart_points(
    objective: &Objective,
    layout: &Layout,
    chosen: &Refined,
    scored: Vec<(f64, String, FabricParams)>,
    held: &[usize],
    opts: &FitOptions,
    plan: &Plan,
) -> Vec<RestartPoint> {
    // Each gets a short run: their losses before it do not tell which basin is deeper
    // (held-out photo 4: the grid's 0.060 ended at 0.030, the scan's 0.059 at 0.056).
    let short = |(loss, name, params): (f64, String, FabricParams)| RestartPoint {
        loss,
        name,
        params,
        iterations: plan.start_iterations,
    };
    let mut points: Vec<RestartPoint> = scored.into_iter().take(GEOMETRY_RUNS).map(short).collect();
    points
        .extend(density_scan(objective, layout, chosen, &opts.hold, DENSITY_SCAN_STEPS).map(short));
    // Every level gets its run: judged at the answer's geometry, which has adapted to its
    // own Q, the true level ranked fourth or lower on held-out photo 21.
    if opts.noise_level.is_none()
        && chosen.terms.texture > crate::texture_restarts::NOISE_LEVEL_GATE
    {
        points.extend(
            noise_level_points(objective, chosen, held, &plan.start_noise_grid)
                .into_iter()
                .map(|(loss, name, params)| RestartPoint {
                    loss,
                    name,
                    params,
                    iterations: NOISE_LEVEL_RUN_ITERATIONS,
                }),
        );
    }
    points
}

/// The high start's short run `head` given the rest of the refinement's iterations, then
/// its tail ([`refine_tail`]).
fn high_start_to_the_end(
    objective: &Objective,
    layout: &Layout,
    pattern: &str,
    head: Refined,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<Refined> {
    let rest = plan.iterations.saturating_sub(plan.start_iterations);
    let more = refine(
        objective,
        &without_gain(layout),
        &head.params,
        head.gain,
        opts.method,
        rest,
        None,
    )?;
    refine_tail(
        objective,
        layout,
        pattern,
        merge(head, more),
        opts,
        plan,
        log,
    )
}

/// The start at high relief is refined to the end where its short run ended within this
/// factor of the best other short run's loss ([`texture_restarts`]). On held-out photos 4
/// and 37, where it found the truth's basin, it was 1.2 and 1.7 times; the factor is read
/// off those two (docs/results.md, "The start again at high relief").
pub const HIGH_RELIEF_RATIO: f64 = 2.0;

/// The lower of the answer so far and a restart's tail (the counts and warnings of both);
/// `adopted` set where the tail is lower.
fn lower_of(answer: Refined, tail: Refined, adopted: &mut bool) -> Refined {
    if tail.terms.total < answer.terms.total {
        *adopted = true;
        at_point(&answer, &tail, tail.clone())
    } else {
        at_point(&tail, &answer, answer.clone())
    }
}

/// The candidate's start again with both yarns' relief at [`HIGH_RELIEF`] (the answer's
/// pattern and densities, held parameters kept), its noise level chosen and its albedos
/// solved over the start's grid, as one more short run of [`texture_restarts`]. FabricNet's
/// relief regresses to the middle of Table 2's range: held-out photos 4 and 37, shiny yarns
/// of relief 1.7–2.0, started at 1.1–1.5 and ended in a basin of relief about 1 with their
/// specular albedos 0.3–0.7 low, which no restart from that answer left (the grid's
/// β = 2 point of both yarns, at the answer's Q, ran to 0.032 against the truth's 0.003);
/// started at relief 2 the refinement found both (docs/results.md). None where the relief
/// is given or the start's loss is not finite.
fn high_relief_start(
    objective: &Objective,
    layout: &Layout,
    chosen: &Refined,
    start: &FabricParams,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Option<RestartPoint> {
    let reliefs = [System::Warp, System::Weft].map(|s| index_of(s, Quantity::HeightfieldScale));
    if reliefs.iter().all(|i| opts.hold.iter().any(|h| h.0 == *i)) {
        return None;
    }
    let mut p = start.clone();
    p.pattern = chosen.params.pattern.clone();
    p.warp.density = chosen.params.warp.density;
    p.weft.density = chosen.params.weft.density;
    for i in reliefs {
        CONTINUOUS[i].set(&mut p, HIGH_RELIEF);
    }
    for &(i, v) in &opts.hold {
        CONTINUOUS[i].set(&mut p, v);
    }
    let loss = loss_at(objective, layout, &p);
    if !loss.is_finite() {
        return None;
    }
    let (loss, params) = if opts.noise_level.is_some() || plan.start_noise_grid.is_empty() {
        let solved = solved_albedos(objective, &p, 1.0, &opts.hold)?;
        (loss_at(objective, layout, &solved), solved)
    } else {
        // The restarts' stage counts this time, not the start's noise search.
        let counted = log.timings.noise_search_s;
        let levels = search_start_noise_level(
            objective,
            layout,
            &p,
            loss,
            &plan.start_noise_grid,
            &opts.hold,
            log,
        );
        log.timings.noise_search_s = counted;
        let levels = levels.ok()?;
        let q = levels.solved.unwrap_or(levels.as_they_came);
        (loss_at(objective, layout, &q), q)
    };
    Some(RestartPoint {
        loss,
        name: format!("the start at relief {HIGH_RELIEF}"),
        params,
        iterations: plan.start_iterations,
    })
}

/// The relief of both yarns in [`high_relief_start`]: the top of Table 2's range (0.1–2).
pub const HIGH_RELIEF: f64 = 2.0;

/// The grid variants of `at` ([`crate::texture_restarts::variants`]), each with its albedos
/// solved on its basis images and judged there, best first; and how many were tried.
fn grid_points(
    objective: &Objective,
    at: &Refined,
    held: &[usize],
) -> (Vec<(f64, String, FabricParams)>, usize) {
    let candidates = crate::texture_restarts::variants(&at.params, held);
    // Side by side: a basis is one small lobe pass of each view.
    let mut scored: Vec<(f64, String, FabricParams)> = candidates
        .par_iter()
        .filter_map(|(name, q)| {
            let (l, solved) = with_solved_albedos(objective, q, at.gain, held)?;
            Some((l, name.clone(), solved))
        })
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    (scored, candidates.len())
}

/// `q` with its albedos solved on its own basis images (held ones kept), and its loss
/// judged there; none where the bases fail or the loss is not finite.
fn with_solved_albedos(
    objective: &Objective,
    q: &FabricParams,
    gain: f64,
    held: &[usize],
) -> Option<(f64, FabricParams)> {
    let basis = objective.albedo_basis(q).ok()?;
    let solved = objective.solve_with(&basis, q, gain, held);
    let l = objective.basis_loss(&basis, &solved, gain);
    l.is_finite().then_some((l, solved))
}

/// The answer at each other noise level of `grid`, its albedos solved on that level's
/// basis images and judged there, in the grid's order. Held albedos stay.
fn noise_level_points(
    objective: &Objective,
    at: &Refined,
    held: &[usize],
    grid: &[u32],
) -> Vec<(f64, String, FabricParams)> {
    grid.par_iter()
        .filter(|&&q| q as i64 != at.params.noise_level)
        .filter_map(|&q| {
            let p = FabricParams {
                noise_level: q as i64,
                ..at.params.clone()
            };
            let (l, solved) = with_solved_albedos(objective, &p, at.gain, held)?;
            Some((l, format!("noise level {q}"), solved))
        })
        .collect()
}

/// A short run from each of `starts` (its own iterations), side by side, in their order.
fn short_runs(
    objective: &Objective,
    layout: &Layout,
    starts: &[RestartPoint],
    gain: f64,
    method: Method,
) -> Vec<Result<Refined>> {
    starts
        .par_iter()
        .map(|s| {
            refine(
                objective,
                layout,
                &s.params,
                gain,
                method,
                s.iterations,
                None,
            )
        })
        .collect()
}

/// Each yarn system's density scaled by 1 ± k · [`DENSITY_SCAN_STEP`], k = 1 … `steps`, at
/// `at`'s other parameters: both axes scanned from `at`, the one that gains most moved, then
/// the other scanned again from there (a warp 5 % off moves the weft's own minimum). The
/// texture term's minimum in density is narrow (about ±2 %) and Gauss–Newton does not cross
/// to it from a few per cent away (held-out photo 13, a satin's warp 3.6 % low). Returns the
/// point (its loss, its name) where it is lower than `at`'s; a held density stays.
fn density_scan(
    objective: &Objective,
    layout: &Layout,
    at: &Refined,
    hold: &[(usize, f64)],
    steps: i32,
) -> Option<(f64, String, FabricParams)> {
    let loss = |q: &FabricParams| loss_with_gain(objective, layout, q, at.gain);
    let fitted = [at.params.warp.density, at.params.weft.density];
    // The best (loss, factor) of one axis from `factors`, the other axis as it is there; the
    // points evaluated side by side (a loss is two small renders and a serial FFT), the best
    // taken in the order of the steps.
    let scan = |axis: usize, factors: [f64; 2], bar: f64| {
        let point = |k: i32| {
            let mut f = factors;
            f[axis] *= 1.0 + DENSITY_SCAN_STEP * k as f64;
            let q = with_free_densities(&at.params, [fitted[0] * f[0], fitted[1] * f[1]], hold);
            (f[axis], q)
        };
        let density = |q: &FabricParams| [q.warp.density, q.weft.density][axis];
        if density(&point(1).1) == fitted[axis] * factors[axis] {
            // Held: nothing to scan.
            return (bar, factors[axis]);
        }
        let steps: Vec<i32> = (-steps..=steps).filter(|&k| k != 0).collect();
        let losses: Vec<(f64, f64)> = steps
            .par_iter()
            .map(|&k| {
                let (f, q) = point(k);
                (loss(&q), f)
            })
            .collect();
        let mut best = (bar, factors[axis]);
        for (l, f) in losses {
            if l < best.0 {
                best = (l, f);
            }
        }
        best
    };
    let bar = at.terms.total;
    let each = [scan(0, [1.0; 2], bar), scan(1, [1.0; 2], bar)];
    let first = if each[0].0 <= each[1].0 { 0 } else { 1 };
    let mut factors = [1.0; 2];
    factors[first] = each[first].1;
    let (l, f) = scan(1 - first, factors, each[first].0);
    factors[1 - first] = f;
    if factors == [1.0, 1.0] {
        return None;
    }
    let q = with_free_densities(
        &at.params,
        [fitted[0] * factors[0], fitted[1] * factors[1]],
        hold,
    );
    let name = format!("densities × {:.3}, {:.3}", factors[0], factors[1]);
    Some((l, name, q))
}

/// Stage 6b: the best short run continued for the rest of the plan's iterations, Q searched
/// again at the refined parameters (unless given), and a polish with the gain free.
fn refine_tail(
    objective: &Objective,
    layout: &Layout,
    name: &str,
    head: Refined,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<Refined> {
    let cb = refine_progress(log, name);
    let refine_layout = without_gain(layout);
    let rest = if opts.noise_level.is_none() {
        plan.iterations.saturating_sub(plan.start_iterations)
    } else {
        plan.iterations
    };
    let t = Instant::now();
    let tail = refine(
        objective,
        &refine_layout,
        &head.params,
        head.gain,
        opts.method,
        rest,
        Some(&cb),
    )?;
    log.timings.refine_s += t.elapsed().as_secs_f64();
    let mut r = merge(head, tail);
    let best_q = if opts.noise_level.is_some() {
        r.params.noise_level
    } else {
        search_noise_level(
            objective,
            &refine_layout,
            &r.params,
            r.gain,
            r.terms.total,
            &plan.noise_levels,
            name,
            log,
        )?
    };
    let t = Instant::now();
    let mut p = r.params.clone();
    p.noise_level = best_q;
    let polished = refine(
        objective,
        layout,
        &p,
        r.gain,
        opts.method,
        plan.polish_iterations,
        Some(&cb),
    )?;
    r = merge(r, polished);
    log.timings.refine_s += t.elapsed().as_secs_f64();
    Ok(r)
}

/// The refinement adapts the continuous parameters to whatever Q it starts at, and a later
/// search at fixed parameters then keeps that Q (a held-out twill of Q = 1 stayed at
/// FabricNet's 5, its loss 10× the truth's). So a short run from the start and from each
/// of `others` (one per Q) decides where the full refinement continues.
fn noise_level_runs(
    objective: &Objective,
    layout: &Layout,
    start: Refined,
    others: &[FabricParams],
    method: Method,
    plan: &Plan,
) -> Result<Refined> {
    let mut best = start;
    // One run per level: the first start's parameters went through the optimiser's
    // coordinates and back, so an equal start at its level differs from it by rounding.
    let mut starts = vec![best.params.clone()];
    for p in others {
        if !starts.iter().any(|s| s.noise_level == p.noise_level) {
            starts.push(p.clone());
        }
    }
    let mut spent = (0, 0);
    for p in starts {
        let r = refine(
            objective,
            layout,
            &p,
            1.0,
            method,
            plan.start_iterations,
            None,
        )?;
        spent = (spent.0 + r.iterations, spent.1 + r.evaluations);
        if r.terms.total < best.terms.total {
            best = r;
        }
    }
    best.iterations = spent.0;
    best.evaluations = spent.1;
    Ok(best)
}

/// The noise level with the lowest loss on `grid` at fixed parameters `p` and gain, whose
/// own loss at their own Q is `loss`; its time goes to the report's Q search.
#[allow(clippy::too_many_arguments)]
fn search_noise_level(
    objective: &Objective,
    layout: &Layout,
    p: &FabricParams,
    gain: f64,
    loss: f64,
    grid: &[u32],
    name: &str,
    log: &mut Log,
) -> Result<i64> {
    let t = Instant::now();
    let mut best = (loss, p.noise_level);
    for &q in grid {
        if q as i64 == p.noise_level {
            continue;
        }
        let mut at_q = p.clone();
        at_q.noise_level = q as i64;
        let l = objective.evaluate(layout, &at_q, gain, false)?.terms.total;
        log.say("noise level", Some(name), q as usize, l);
        if l < best.0 {
            best = (l, q as i64);
        }
    }
    log.timings.noise_search_s += t.elapsed().as_secs_f64();
    Ok(best.1)
}

/// The start's noise level, judged over every level of `grid` at the start's parameters
/// twice: with its colours as they came, and with the albedos solved at that level
/// (`albedo.rs`; the start's colours were chosen at FabricNet's Q, and judged there a wrong
/// Q can win only because its noise makes up for colours that suit no Q). Returns the best
/// of each ([`StartLevels`]). Every level is tried: each Q has its own noise, and the loss
/// over Q is rough (a coarse-to-fine search missed a held-out photo's Q = 1 between 0 and 2).
///
/// Each level costs its basis images (one lobe pass of each view): both losses follow
/// from them, the sensor clamp included (`Objective::basis_loss`).
fn search_start_noise_level(
    objective: &Objective,
    layout: &Layout,
    p: &FabricParams,
    loss: f64,
    grid: &[u32],
    hold: &[(usize, f64)],
    log: &mut Log,
) -> Result<StartLevels> {
    let t = Instant::now();
    let held: Vec<usize> = hold.iter().map(|h| h.0).collect();
    let mut levels: Vec<i64> = grid.iter().map(|&q| q as i64).collect();
    levels.push(p.noise_level);
    levels.sort_unstable();
    levels.dedup();
    let at_level = |q: i64| FabricParams {
        noise_level: q,
        ..p.clone()
    };
    // Each level's bases and solve side by side (one small lobe pass of each view), judged
    // in the levels' order below: (its loss as it came, solved, the solved point), or none
    // where its bases fail.
    let judged: Vec<Option<(f64, f64, FabricParams)>> = levels
        .par_iter()
        .map(|&q| {
            let at_q = at_level(q);
            let basis = objective.albedo_basis(&at_q).ok()?;
            let l = if q == p.noise_level {
                loss
            } else {
                objective.basis_loss(&basis, &at_q, 1.0)
            };
            let v = objective.solve_with(&basis, &at_q, 1.0, &held);
            let lv = objective.basis_loss(&basis, &v, 1.0);
            Some((l, lv, v))
        })
        .collect();
    let mut as_they_came = (loss, p.clone());
    let mut solved: Option<(f64, FabricParams)> = None;
    for (q, judged) in levels.into_iter().zip(judged) {
        let at_q = at_level(q);
        let Some((l, lv, v)) = judged else {
            let l = loss_at(objective, layout, &at_q);
            if l < as_they_came.0 {
                as_they_came = (l, at_q);
            }
            continue;
        };
        log.say("noise level", Some("start"), q as usize, l.min(lv));
        if l < as_they_came.0 {
            as_they_came = (l, at_q);
        }
        if solved.as_ref().is_none_or(|s| lv < s.0) {
            solved = Some((lv, v));
        }
    }
    log.timings.noise_search_s += t.elapsed().as_secs_f64();
    Ok(StartLevels {
        as_they_came: as_they_came.1,
        solved: solved.filter(|s| s.0 < as_they_came.0).map(|s| s.1),
    })
}

/// The second track of [`refine_head`] is refined to the end only when its loss after the
/// short runs is within this factor of the first's (after the swap restarts): on the 20
/// held-out photos and the bundled sample it won once, at 1.03×, and lost all 16 times it
/// was above 1.5× (1.7–56×; docs/results.md).
pub const SECOND_TRACK_RATIO: f64 = 1.5;

/// The tracks of [`refine_head`], as report.json names them.
pub const TRACK_AS_THEY_CAME: &str = "colours as they came";
pub const TRACK_SOLVED: &str = "albedos solved";

/// The start's best noise level with its colours as they came, and, where it fits better,
/// with its albedos solved at its best level.
struct StartLevels {
    as_they_came: FabricParams,
    solved: Option<FabricParams>,
}

/// A later refinement continuing an earlier one: its point if it is no worse, the counts and
/// warnings of both.
fn merge(earlier: Refined, later: Refined) -> Refined {
    let point = if later.terms.total <= earlier.terms.total {
        later.clone()
    } else {
        earlier.clone()
    };
    at_point(&earlier, &later, point)
}

/// `point` (its parameters, gain and loss), with the counts and warnings of both runs.
fn at_point(earlier: &Refined, later: &Refined, point: Refined) -> Refined {
    let mut warnings = earlier.warnings.clone();
    warnings.extend(later.warnings.iter().cloned());
    Refined {
        iterations: earlier.iterations + later.iterations,
        evaluations: earlier.evaluations + later.evaluations,
        warnings,
        ..point
    }
}

/// Stage 7: the pattern. The loss as a negative log-likelihood at temperature
/// [`PATTERN_TEMPERATURE`], FabricNet's probability as the prior; without refinement
/// (`--no-refine`, "FabricNet alone") the network's own choice stands.
fn choose(
    mut results: Vec<(Refined, CandidateReport)>,
    no_refine: bool,
) -> (Refined, Vec<CandidateReport>) {
    let score = |r: &(Refined, CandidateReport)| {
        if no_refine && r.1.probability.is_some() {
            -log_prior(r.1.probability)
        } else {
            score(r.0.terms.total, r.1.probability)
        }
    };
    let best = (0..results.len())
        .min_by(|&a, &b| score(&results[a]).total_cmp(&score(&results[b])))
        .expect("at least one candidate");
    let reports = results.iter().map(|r| r.1.clone()).collect();
    (results.swap_remove(best).0, reports)
}

/// Largest repeat read from a photo, each way (the issue's drafts go up to 8 × 8).
pub const MAX_READ_DRAFT: usize = 8;

/// What a read draft's size costs against the built-ins: its loss is multiplied by
/// 1 + `DRAFT_SIZE_COST` · (warps · wefts) before it is compared with the chosen built-in's
/// (a 4 × 4 draft must fit 6 % better, an 8 × 8 one 22 %), so that a misread crossing or
/// two never turn a plain weave into an 8 × 8 draft that fits the noise.
pub const DRAFT_SIZE_COST: f64 = 0.0035;

/// The lattices tried, per axis, as multiples of the fitted density: a draft's repeat of W
/// ends puts spectral peaks at k/W of the yarn frequency, and the spectrum stage, which
/// matches the built-ins' spectra, may have taken the k-th for the yarns (measured on
/// random drafts: 1/3, 1/2, 2/3, 3/4, 7/6, 6/5, 8/5, 2 and 3 of the truth).
const LATTICE_RATIOS: [f64; 22] = [
    1.0 / 3.0,
    3.0 / 8.0,
    2.0 / 5.0,
    1.0 / 2.0,
    3.0 / 5.0,
    2.0 / 3.0,
    3.0 / 4.0,
    4.0 / 5.0,
    5.0 / 6.0,
    7.0 / 8.0,
    8.0 / 7.0,
    6.0 / 5.0,
    5.0 / 4.0,
    4.0 / 3.0,
    3.0 / 2.0,
    8.0 / 5.0,
    5.0 / 3.0,
    2.0,
    5.0 / 2.0,
    8.0 / 3.0,
    3.0,
    7.0 / 6.0,
];

/// Lattices read in full after the scan.
const LATTICES_READ: usize = 2;

/// Where the fitted lattice does not read as the chosen pattern and the chosen answer does
/// not explain the texture: each axis's density scanned over [`LATTICE_RATIOS`] (the other
/// held, each snapped to the photo's own spectral peak within 3 %), the axis that gains
/// most first, then the other from there, by the reading's
/// [`crate::draft::DraftReading::quality`]. Two lattices whose readings are consistent
/// at one differ only in the loss, so the [`LATTICES_READ`] best are read in full and the
/// caller refines them. A density the user gave is not scanned.
fn read_at_other_lattices(
    marginals: Option<&Marginals>,
    reader: &crate::draft::DraftReader,
    fitted: [f64; 2],
    hold: &[(usize, f64)],
) -> Result<Vec<crate::draft::DraftReading>> {
    use crate::draft::Depth;
    let spec = &CONTINUOUS[index_of(System::Warp, Quantity::Density)];
    let held = [System::Warp, System::Weft]
        .map(|sys| hold.iter().any(|h| h.0 == index_of(sys, Quantity::Density)));
    let quality = |r: &Option<crate::draft::DraftReading>| r.as_ref().map_or(0.0, |r| r.quality());
    // A multiple of the fitted density carries its error times the multiple; the photo's
    // own spectral peak nearby (within 3 %) is the better guess.
    let peaks = match marginals {
        Some(m) => [0, 1].map(|a| crate::spectrum::peak_densities(m, a)),
        None => [Vec::new(), Vec::new()],
    };
    let snap = |d: f64, peaks: &[f64]| {
        peaks
            .iter()
            .copied()
            .filter(|p| (p / d - 1.0).abs() < 0.03)
            .min_by(|a, b| (a / d - 1.0).abs().total_cmp(&(b / d - 1.0).abs()))
            .unwrap_or(d)
    };
    let mut tried: Vec<([f64; 2], f64)> = Vec::new();
    let mut scan_axis = |centre: [f64; 2], axis: usize| -> Result<([f64; 2], f64)> {
        let mut best = (centre, quality(&reader.read(centre, Depth::Scan)?));
        if held[axis] {
            return Ok(best);
        }
        for ratio in LATTICE_RATIOS {
            let mut d = centre;
            d[axis] = snap(d[axis] * ratio, &peaks[axis]);
            if (spec.valid.min..=spec.valid.max).contains(&d[axis]) {
                let q = quality(&reader.read(d, Depth::Scan)?);
                tried.push((d, q));
                if q > best.1 {
                    best = (d, q);
                }
            }
        }
        Ok(best)
    };
    let (warp, weft) = (scan_axis(fitted, 0)?, scan_axis(fitted, 1)?);
    let (first, then) = if warp.1 >= weft.1 {
        (warp, 1)
    } else {
        (weft, 0)
    };
    scan_axis(first.0, then)?;
    tried.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut out: Vec<crate::draft::DraftReading> = Vec::new();
    let mut read: Vec<[f64; 2]> = vec![fitted];
    for (d, _) in tried {
        if out.len() >= LATTICES_READ {
            break;
        }
        if read
            .iter()
            .any(|r| (0..2).all(|a| (r[a] / d[a] - 1.0).abs() < 0.01))
        {
            continue;
        }
        read.push(d);
        if let Some(r) = reader.read(d, Depth::Full)? {
            out.push(r);
        }
    }
    Ok(out)
}

/// Lattices of the repeat's comb read in full after their scan ([`read_at_comb_lattices`]).
const COMB_LATTICES_READ: usize = 3;

/// A fitted density within this of a multiple of the repeat's comb lies on it (the comb is
/// within 0.4 % of the truth on the random drafts of docs/results.md).
const COMB_TOLERANCE: f64 = 0.02;

/// Stage 7b, where the fitted lattice does not confirm the chosen pattern: the draft read at
/// the lattices of the photo's repeat comb ([`crate::repeat_comb`]). The comb gives the
/// repeat's period along each axis and no pattern; a draft W × H has its yarns at W and H
/// times the comb's frequencies, so every W × H up to [`MAX_READ_DRAFT`] is scanned (a
/// reading stands where its smallest repeat is W × H itself: a smaller one would repeat
/// more often than the photo does). Every such lattice is commensurate with the photo's
/// repeat, so every reading is consistent; but at a wrong one each cell mixes parts of two
/// crossings and the votes are weaker, so the [`COMB_LATTICES_READ`] of highest
/// [`crate::draft::DraftReading::quality`] are read in full for the caller to refine, and
/// the loss decides there (ranked by the loss at the chosen answer's other parameters
/// instead, the lattice nearest the wrong answer's won on the random drafts of
/// docs/results.md). A density the user gave stays, and only multiples near it are read.
fn read_at_comb_lattices(
    reader: &crate::draft::DraftReader,
    comb: &crate::repeat_comb::RepeatComb,
    fitted: [f64; 2],
    hold: &[(usize, f64)],
) -> Result<Vec<crate::draft::DraftReading>> {
    use crate::draft::Depth;
    let ps = reader.scene();
    let spec = &CONTINUOUS[index_of(System::Warp, Quantity::Density)];
    let finest = crate::spectrum::centre_mm_per_px(ps).map_or(spec.valid.max, |mm| {
        fabric_model::yarn::MM_PER_INCH / (crate::yarn_lattice::PERIOD_PX.0 * mm)
    });
    let held = [System::Warp, System::Weft].map(|sys| {
        hold.iter()
            .find(|h| h.0 == index_of(sys, Quantity::Density))
            .map(|h| h.1)
    });
    let mut scanned: Vec<(f64, [f64; 2])> = Vec::new();
    for ends in 2..=MAX_READ_DRAFT {
        for picks in 2..=MAX_READ_DRAFT {
            let mut d = comb.densities(ends, picks);
            let usable = (0..2).all(|a| {
                let in_range = (spec.valid.min..=spec.valid.max.min(finest)).contains(&d[a]);
                in_range && held[a].is_none_or(|h| (d[a] / h - 1.0).abs() < COMB_TOLERANCE)
            });
            let at_fitted = (0..2).all(|a| (d[a] / fitted[a] - 1.0).abs() < 0.01);
            if !usable || at_fitted {
                continue;
            }
            for a in 0..2 {
                d[a] = held[a].unwrap_or(d[a]);
            }
            let Some(r) = reader.read(d, Depth::Scan)? else {
                continue;
            };
            if !r.is_read() || r.draft.len() != picks || r.draft[0].len() != ends {
                continue;
            }
            // The size's cost as in the choice: at half-yarn cells a reading is as
            // consistent as at whole ones.
            let (_, cost) = pattern_of_reading(&r.draft);
            scanned.push((r.quality() / cost, d));
        }
    }
    scanned.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut out = Vec::new();
    for (_, d) in scanned.into_iter().take(COMB_LATTICES_READ) {
        if let Some(r) = reader.read(d, Depth::Full)? {
            out.push(r);
        }
    }
    Ok(out)
}

/// Stage 7b: the draft read from the photo at the chosen candidate's lattice
/// ([`crate::draft`]), and, where that does not confirm the chosen pattern and the chosen
/// answer does not explain the photo, at the lattices of its repeat comb
/// ([`read_at_comb_lattices`]). Each reading that is not the chosen pattern (up to a shift)
/// becomes a candidate of its own ([`reading_head`]); the leader is refined to the end and
/// replaces the choice when its loss, times its size's cost, is lower.
#[allow(clippy::too_many_arguments)]
fn draft_candidate(
    photo: &Photo,
    fit_scene: &Scene,
    objective: &Objective,
    layout: &Layout,
    chosen: Refined,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<(Refined, DraftReport)> {
    use crate::draft::{Depth, DraftReader};
    use fabric_model::pattern::same_up_to_shift;
    let mut scene = fit_scene.clone();
    scene.image.exposure *= chosen.gain;
    let ps = scene.prepare()?;
    let reader = DraftReader::new(photo, &ps, &chosen.params, MAX_READ_DRAFT, opts.seed)?;
    let fitted = [chosen.params.warp.density, chosen.params.weft.density];
    let at_fitted = match &reader {
        Some(r) => r.read(fitted, Depth::Full)?,
        None => None,
    };
    let chosen_draft = chosen.params.pattern.compile()?.draft().to_vec();
    let other =
        |r: &crate::draft::DraftReading| r.is_read() && !same_up_to_shift(&r.draft, &chosen_draft);
    let confirmed = at_fitted.as_ref().is_some_and(|r| r.is_read() && !other(r));
    let mut readings: Vec<crate::draft::DraftReading> = at_fitted.iter().cloned().collect();
    if let (false, Some(reader)) = (confirmed, &reader) {
        // The photo's repeat comb (`repeat_comb.rs`): the chosen pattern's repeat at the
        // fitted lattice is the photo's repeat, or the lattice is a multiple of some other.
        let marginals = patch_geometry(&ps, 0.0).and_then(|g| photo_marginals(photo, &ps, &g));
        let comb = marginals.as_ref().and_then(crate::repeat_comb::repeat_comb);
        let on_comb = comb.is_none_or(|c| {
            let d = c.densities(chosen_draft[0].len(), chosen_draft.len());
            (0..2).all(|a| (fitted[a] / d[a] - 1.0).abs() < COMB_TOLERANCE)
        });
        let explained = on_comb
            && texture_match(photo, &ps, &chosen.params, opts.seed)?
                >= SCAN_BELOW_SPECTRUM_CORRELATION;
        if !explained {
            if let Some(c) = &comb {
                readings.extend(read_at_comb_lattices(reader, c, fitted, &opts.hold)?);
            }
            if plan.lattice_scan {
                readings.extend(read_at_other_lattices(
                    marginals.as_ref(),
                    reader,
                    fitted,
                    &opts.hold,
                )?);
            }
        }
    }
    let mut report = DraftReport {
        reading: at_fitted.clone(),
        candidate: None,
        loss: None,
        score: None,
        chosen_loss: chosen.terms.total,
        entered: false,
        reason: String::new(),
        lattice: None,
    };
    if let (true, Some(reading)) = (confirmed, &at_fitted) {
        report.reason = "the read draft is the chosen pattern".into();
        let (chosen, lattice) =
            adopt_read_lattice(objective, layout, chosen, reading, &opts.hold, opts.method)?;
        report.lattice = Some(lattice);
        return Ok((chosen, report));
    }
    // Every reading's short runs, then the rest of the refinement for the one that leads
    // (with its size's cost): the tail is most of a candidate's time.
    let mut best: Option<(f64, ReadingHead, crate::draft::DraftReading)> = None;
    for r in readings.iter().filter(|r| other(r)) {
        let h = reading_head(objective, layout, &chosen, r, opts, plan, log)?;
        let score = h.head.terms.total * h.cost;
        if best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, h, r.clone()));
        }
    }
    let best = match best {
        Some((_, h, reading)) => {
            let t = Instant::now();
            let name = h.start.params.pattern.name().to_string();
            let refined = refine_tail(objective, layout, &name, h.head, opts, plan, log)?;
            log.timings.refine_s += t.elapsed().as_secs_f64();
            Some((refined.terms.total * h.cost, refined, reading, h.name))
        }
        None => None,
    };
    let Some((score, refined, reading, name)) = best else {
        report.reason = match readings.iter().map(|r| r.agreement).reduce(f64::max) {
            None => format!(
                "no draft could be read at the fitted lattice (too few crossings in the view, or no repeat up to {MAX_READ_DRAFT}x{MAX_READ_DRAFT} in which every yarn interlaces)"
            ),
            Some(a) if a < crate::draft::MIN_AGREEMENT => format!(
                "the crossings do not tell the yarn on top (agreement {a:.2} < {:.2})",
                crate::draft::MIN_AGREEMENT
            ),
            Some(_) => "the read draft is the chosen pattern".into(),
        };
        return Ok((chosen, report));
    };
    report.reading = Some(reading);
    report.candidate = Some(name);
    report.loss = Some(refined.terms.total);
    report.score = Some(score);
    if score < chosen.terms.total {
        report.entered = true;
        report.reason = format!(
            "the read draft fits better: loss {:.3e} ({:.3e} with its size's cost) against {:.3e}",
            refined.terms.total, score, chosen.terms.total
        );
        Ok((at_point(&chosen, &refined, refined.clone()), report))
    } else {
        report.reason = format!(
            "the chosen pattern fits better: loss {:.3e} against the read draft's {:.3e} ({:.3e} with its size's cost)",
            chosen.terms.total, refined.terms.total, score
        );
        Ok((chosen, report))
    }
}

/// The loss may rise by this fraction where a confirmed reading's densities replace the
/// fitted ones, as for a hold: the texture term's density profile is rough at the scale of a
/// few tenths of a percent (docs/results.md, "1-D loss profiles"), and within that the
/// lattice knows better. On the held-out set the readings that raised the loss by more
/// (6–22 %) were the ones further from the truth than the fit.
pub const READ_LATTICE_TOLERANCE: f64 = HOLD_LOSS_TOLERANCE;

/// Stage 7b: the densities of a reading that confirmed the chosen pattern. The reader's
/// lattice (every crossing of a view up to 768² pixels, its scale resolved to 0.08 %)
/// measures the densities more finely than the loss's 128² crop tells them apart: on the
/// held-out set its median error was 0.24 % against the fit's 0.38 % (docs/results.md). Its
/// densities replace the fitted ones (a density the user held stays) unless the loss rises
/// by more than [`READ_LATTICE_TOLERANCE`].
fn adopt_read_lattice(
    objective: &Objective,
    layout: &Layout,
    chosen: Refined,
    reading: &crate::draft::DraftReading,
    hold: &[(usize, f64)],
    method: Method,
) -> Result<(Refined, ReadLattice)> {
    let q = with_free_densities(&chosen.params, reading.photo_densities(), hold);
    let at = refine(objective, layout, &q, chosen.gain, method, 0, None)?;
    let adopted = q != chosen.params
        && at.terms.total.is_finite()
        && at.terms.total <= chosen.terms.total * (1.0 + READ_LATTICE_TOLERANCE);
    let lattice = ReadLattice {
        densities: [q.warp.density, q.weft.density],
        loss: at.terms.total,
        fitted_loss: chosen.terms.total,
        adopted,
    };
    let out = if adopted {
        at_point(&chosen, &at, at.clone())
    } else {
        chosen
    };
    Ok((out, lattice))
}

/// `p` with its warp and weft densities set to `densities`, but for those held (`--hold`).
fn with_free_densities(
    p: &FabricParams,
    densities: [f64; 2],
    hold: &[(usize, f64)],
) -> FabricParams {
    let mut q = p.clone();
    for (system, d) in [System::Warp, System::Weft].into_iter().zip(densities) {
        let i = index_of(system, Quantity::Density);
        if !hold.iter().any(|h| h.0 == i) {
            CONTINUOUS[i].set(&mut q, d);
        }
    }
    q
}

/// A read draft as the built-in it equals up to a shift (cost 1) or as itself (cost
/// 1 + [`DRAFT_SIZE_COST`] · size).
fn pattern_of_reading(draft: &[Vec<u8>]) -> (PatternSpec, f64) {
    use fabric_model::pattern::same_up_to_shift;
    match BuiltinPattern::ALL
        .into_iter()
        .find(|b| same_up_to_shift(draft, &b.draft()))
    {
        Some(b) => (PatternSpec::Builtin(b), 1.0),
        None => {
            let size = draft.len() * draft[0].len();
            (
                PatternSpec::Draft(draft.to_vec()),
                1.0 + DRAFT_SIZE_COST * size as f64,
            )
        }
    }
}

/// A reading as a candidate after its short runs (stage 6a), for [`refine_tail`] to finish.
struct ReadingHead {
    name: String,
    /// 1 + [`DRAFT_SIZE_COST`] · size for a draft, 1 for a built-in.
    cost: f64,
    start: Start,
    head: Refined,
}

/// A reading as a candidate of its own (stage 6a): as the built-in it equals or as a
/// draft ([`pattern_of_reading`]), at the reading's densities, from the chosen answer's
/// other parameters, the Q grid, the short runs and the exchange of warp and weft.
fn reading_head(
    objective: &Objective,
    layout: &Layout,
    chosen: &Refined,
    reading: &crate::draft::DraftReading,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<ReadingHead> {
    // The reading's warp and weft are the chosen answer's, whose colours may be each
    // other's: the draft and its complement, each with its albedos solved, and the lower
    // loss goes on.
    let complement = crate::draft::complement(&reading.draft);
    let oriented = [reading.draft.clone(), complement].map(|draft| {
        let (pattern, cost) = pattern_of_reading(&draft);
        // The chosen answer holds what the user held; its densities stay where held.
        let mut p = with_free_densities(&chosen.params, reading.photo_densities(), &opts.hold);
        p.pattern = pattern;
        let p = solved_albedos(objective, &p, 1.0, &opts.hold).unwrap_or(p);
        (loss_at(objective, layout, &p) * cost, cost, p)
    });
    let [a, b] = oriented;
    let (_, cost, start) = if b.0 < a.0 { b } else { a };
    let name = start.pattern.name().to_string();
    // As a candidate of its own (stage 6): the chosen answer's other parameters were
    // fitted to another pattern, and from them a short refinement at the chosen answer's Q
    // stayed far from the truth's basin on random drafts (docs/results.md).
    let start = Start {
        params: start,
        probability: None,
        spectrum: None,
    };
    let t = Instant::now();
    let start_loss = loss_at(objective, layout, &start.params);
    let mut tracks = refine_head(objective, layout, &start, start_loss, opts, plan, log)?;
    let (_, head) = tracks.remove(0);
    let (head, _) = swap_restarts(objective, layout, head, &opts.hold, opts.method, plan)?;
    log.timings.refine_s += t.elapsed().as_secs_f64();
    Ok(ReadingHead {
        name,
        cost,
        start,
        head,
    })
}

/// Below this crop spectrum correlation between the chosen answer and the photo, the
/// built-in does not explain the texture and other lattices are scanned for a draft (the
/// held-out built-in fits: median 0.98; fits of random drafts as built-ins: 0.73–0.97).
pub const SCAN_BELOW_SPECTRUM_CORRELATION: f64 = 0.95;

/// The crop's texture spectrum correlation between `params` rendered through `ps` and the
/// photo (the quality stage's measure; NaN where the crop is not a power of two).
fn texture_match(
    photo: &Photo,
    ps: &PreparedScene,
    params: &FabricParams,
    seed: u64,
) -> Result<f64> {
    let (_, pc, rc) = display_crop(photo, ps, params, seed)?;
    let c = 128u32.min(photo.side) as usize;
    Ok(if c.is_power_of_two() {
        spectrum_correlation(&pc, &rc, c)
    } else {
        f64::NAN
    })
}

/// The photo's centre crop (at most 128², [`crop_window`]) and `params` rendered over it at
/// 4 spp: the render, and both as display values (the encoded luminance).
fn display_crop(
    photo: &Photo,
    ps: &PreparedScene,
    params: &FabricParams,
    seed: u64,
) -> Result<(fabric_model::Image, Vec<f64>, Vec<f64>)> {
    let enc = ps.scene.image.encoding;
    let display = |p: [f32; 3]| encode(luminance(p.map(|v| v.clamp(0.0, 1.0))), enc) as f64;
    let c = 128u32.min(photo.side);
    let win = crop_window(photo.side, c);
    let st = RenderSettings {
        window: win,
        width: c,
        height: c,
        spp: 4,
        seed: seed ^ 0xc0,
        clamp: None,
    };
    let cr = render(params, ps, &st, None)?;
    let pc: Vec<f64> = (win.y0 as u32..win.y1 as u32)
        .flat_map(|y| (win.x0 as u32..win.x1 as u32).map(move |x| (x, y)))
        .map(|(x, y)| display(photo.at(x, y)))
        .collect();
    let rc: Vec<f64> = cr.rgb.iter().map(|&p| display(p)).collect();
    Ok((cr, pc, rc))
}

/// The Laplace uncertainty at `r` over `layout`.
fn uncertainty_at(objective: &Objective, layout: &Layout, r: &Refined) -> Result<Uncertainty> {
    Ok(laplace_at(objective, layout, r)?.0)
}

/// [`uncertainty_at`], and the exact evaluation it came from.
fn laplace_at(
    objective: &Objective,
    layout: &Layout,
    r: &Refined,
) -> Result<(Uncertainty, Evaluation)> {
    let ev = objective.evaluate_exact(layout, &r.params, r.gain)?;
    let u = laplace(
        layout,
        &layout_values(layout, &r.params, r.gain),
        &ev.residuals,
        ev.jacobian.as_deref().unwrap_or(&[]),
    );
    Ok((u, ev))
}

/// The values of `layout`'s coordinates at `p` and `gain`.
fn layout_values(layout: &Layout, p: &FabricParams, gain: f64) -> Vec<f64> {
    let v = p.continuous();
    let mut values: Vec<f64> = layout.free.iter().map(|&i| v[i]).collect();
    if layout.gain {
        values.push(gain);
    }
    values
}

/// The Laplace uncertainty over `free` (a part of `layout`) from an evaluation over
/// `layout`: its Jacobian without the other columns.
fn laplace_of_part(
    layout: &Layout,
    free: &Layout,
    ev: &Evaluation,
    p: &FabricParams,
    gain: f64,
) -> Uncertainty {
    let keep: Vec<usize> = (0..layout.dim())
        .filter(|&k| match layout.free.get(k) {
            Some(i) => free.free.contains(i),
            None => free.gain,
        })
        .collect();
    let jacobian: Vec<Vec<f64>> = ev
        .jacobian
        .as_deref()
        .unwrap_or(&[])
        .iter()
        .map(|row| keep.iter().map(|&k| row[k]).collect())
        .collect();
    laplace(
        free,
        &layout_values(free, p, gain),
        &ev.residuals,
        &jacobian,
    )
}

/// Stage 8: what the photo can tell. Parameters the Laplace approximation finds unconstrained
/// or degenerate are held and the rest polished; the holds stand only if the loss rises by
/// at most [`HOLD_LOSS_TOLERANCE`]. The uncertainty reported is the final point's. Where
/// every held parameter is one the render does not depend on (optical thickness on 25 of 40
/// held-out photos), there is nothing for the others to polish: the held point is evaluated
/// and its uncertainty is the first one's without those columns (docs/results.md, "The
/// hold without a polish").
fn hold_unconstrained(
    objective: &Objective,
    layout: &Layout,
    chosen: Refined,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<(Refined, Vec<Held>, Option<Uncertainty>)> {
    let (u, ev) = laplace_at(objective, layout, &chosen)?;
    let hold = to_hold(&u);
    if hold.is_empty() {
        return Ok((chosen, Vec::new(), Some(u)));
    }
    let mut p = chosen.params.clone();
    let mut gain = chosen.gain;
    let (free, held) = apply_holds(layout, &hold, &mut p, &mut gain);
    let blind = hold.iter().all(|h| u.params[h.0].unseen());
    let polished = refine(
        objective,
        &free,
        &p,
        gain,
        opts.method,
        if blind { 0 } else { plan.polish_iterations },
        None,
    )?;
    if polished.terms.total > chosen.terms.total * (1.0 + HOLD_LOSS_TOLERANCE) {
        log.warn(format!(
            "holding {} raised the loss from {:.4} to {:.4}: the free fit stands",
            held.iter()
                .map(|h| h.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            chosen.terms.total,
            polished.terms.total
        ));
        return Ok((chosen, Vec::new(), Some(u)));
    }
    // The held point, even where the polish's loss is a little higher: that was the deal.
    let merged = at_point(&chosen, &polished, polished.clone());
    let u = if blind {
        laplace_of_part(layout, &free, &ev, &merged.params, merged.gain)
    } else {
        uncertainty_at(objective, &free, &merged)?
    };
    Ok((merged, held, Some(u)))
}

/// Stage 9: the objective at the truth of a synthetic photo, with the same photo,
/// registration and rotation; the gain fitted alone when the fit fits one. The verdict:
/// `agree` when the answer looks like the truth in the novel view
/// ([`VISIBLE_NOVEL_VIEW_ERROR`]); otherwise `search` when the truth's loss is lower (the
/// search missed it) and `objective` when the answer's is (the objective is biased).
pub fn check_truth(
    objective: &Objective,
    answer: &Refined,
    truth: &FabricParams,
    opts: &FitOptions,
) -> Result<TruthCheck> {
    let at_truth = refine_gain(objective, truth, opts.fit_gain)?;
    let novel_view = novel_view_error(&answer.params, truth, opts.seed)?;
    let verdict = if novel_view.relative_rms <= VISIBLE_NOVEL_VIEW_ERROR {
        Verdict::Agree
    } else if at_truth.terms.total < answer.terms.total {
        Verdict::Search
    } else {
        Verdict::Objective
    };
    let (a, t) = (answer.params.continuous(), truth.continuous());
    let mut errors = BTreeMap::new();
    let mut normalised = Vec::new();
    for (i, spec) in CONTINUOUS.iter().enumerate() {
        let e = if spec.quantity == Quantity::Density {
            a[i] / t[i] - 1.0
        } else {
            a[i] - t[i]
        };
        errors.insert(spec.name.to_string(), e);
        if spec.table2.is_some() && spec.quantity != Quantity::MaxInclination {
            normalised.push(normalised_error(i, a[i], t[i]));
        }
    }
    let q_error = answer.params.noise_level - truth.noise_level;
    normalised.push(q_error.abs() as f64 / MAX_NOISE_LEVEL as f64);
    Ok(TruthCheck {
        loss: at_truth.terms.total,
        terms: at_truth.terms,
        gain: at_truth.gain,
        fit_loss: answer.terms.total,
        pattern_right: answer.params.pattern == truth.pattern,
        colour_orders_right: crate::colour_order::same_order_up_to_shift(
            &answer.params.warp,
            &truth.warp,
        ) && crate::colour_order::same_order_up_to_shift(
            &answer.params.weft,
            &truth.weft,
        ),
        noise_level_error: q_error,
        errors,
        normalised_error: normalised.iter().sum::<f64>() / normalised.len().max(1) as f64,
        novel_view,
        verdict,
    })
}

/// |fitted − true| over the parameter's Table 2 span (densities in log), as the evaluation
/// scripts report it.
fn normalised_error(i: usize, fitted: f64, truth: f64) -> f64 {
    let spec = &CONTINUOUS[i];
    let span = match spec.table2 {
        Some(Sampling::Uniform(a, b)) => b - a,
        Some(Sampling::UniformSquared(a, b)) => b * b - a * a,
        None => spec.valid.max - spec.valid.min,
    };
    match spec.quantity {
        Quantity::Density => (fitted / truth).ln().abs() / (335.0f64 / 45.0).ln(),
        _ => (fitted - truth).abs() / span.abs().max(1e-9),
    }
}

/// Scale the diffuse colours so the render's mean fabric colour matches the photo's.
fn colour_from_photo(objective: &Objective, p: &mut FabricParams) {
    for _ in 0..2 {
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

/// The side of the whole-view preview (`render.png`): the photo's resolution up to this.
/// Rendering and encoding the full 3072² took 5.4 s of a 45 s command (docs/results.md);
/// `fabricfit render params.json --scene scene.json` renders it at the photo's own size.
pub const PREVIEW_SIDE: u32 = 1024;

/// Side of the whole-view comparison of [`quality`], and the samples behind each of its
/// pixels: 256, so that the render is as smooth as the photo's area average (16 leave ~13 %
/// noise, which SSIM would count).
const QUALITY_SIDE: u32 = 128;
const QUALITY_SAMPLES: u32 = 256;

/// The answer's render of the whole view at (at most) [`PREVIEW_SIDE`]², with enough samples
/// per pixel that its [`QUALITY_SIDE`]² average has [`QUALITY_SAMPLES`] behind each pixel.
/// The scene's sensor clamp acts on each sample, each standing for one of the photo's finer
/// pixels, so that a preview pixel is what the photo's pixels average to.
pub fn render_preview(
    params: &FabricParams,
    ps: &PreparedScene,
    seed: u64,
) -> Result<fabric_model::Image> {
    // A photo's scene is square (`photo::photo_scene`), as the photo is.
    let side = ps.width().min(PREVIEW_SIDE);
    let per_pixel = (QUALITY_SIDE as f64 / side as f64).powi(2) * QUALITY_SAMPLES as f64;
    let st = RenderSettings {
        width: side,
        height: side,
        clamp: ps.scene.image.clamp.map(|level| fabric_model::SensorClamp {
            level,
            per_sample: true,
        }),
        ..RenderSettings::full(ps, (per_pixel.ceil() as u32).max(4), seed)
    };
    Ok(render(params, ps, &st, None)?)
}

/// What [`phase_with_orders`] leaves: the scene, objective and answer the fit goes on
/// with, the quality measured on it, the phase's report where it ran, and the orders' report
/// where they were read again.
struct AfterOrders {
    scene: Scene,
    objective: Objective,
    chosen: Refined,
    measured: (Quality, Renders),
    phase: Option<LatticePhaseReport>,
    orders: Option<ColourOrderReport>,
}

/// Stage 9a′, where the colour orders entered and the lattice's phase had not stood: the
/// phase again with the orders in place, and the quality measured again where it is taken.
/// A one-colour model does not resemble a striped photo pixel for pixel, so no crop had
/// lined up (`crop_align::tests::stripes_line_up_only_with_the_stripes_in_the_model`);
/// with the stripes in the model they may. Where the phase is found but the answer does not
/// take it, the orders had been read at the old lattice (a 34-yarn order at a weft 3 % off
/// read as 33 yarns, docs/results.md) and may not suit the phase's: they are read again
/// from the one-colour answer `before` at the phase, and that answer stands where its loss
/// is within the phase's tolerance of the answer's.
#[allow(clippy::too_many_arguments)]
fn phase_with_orders(
    photo: &Photo,
    fit_scene: Scene,
    objective: Objective,
    layout: &Layout,
    (before, chosen): (&Refined, Refined),
    measured: (Quality, Renders),
    (orders, phase): (Option<&ColourOrderReport>, Option<&LatticePhaseReport>),
    opts: &FitOptions,
    plan: &Plan,
    crop_alignment: &mut Option<CropAlignment>,
    log: &mut Log,
) -> Result<AfterOrders> {
    let entered = orders.is_some_and(|o| o.entered);
    let stood = phase.is_some_and(|r| r.adopted);
    let unchanged = |scene, objective, chosen, measured, phase| AfterOrders {
        scene,
        objective,
        chosen,
        measured,
        phase,
        orders: None,
    };
    if !entered || stood || phase.is_none() {
        return Ok(unchanged(fit_scene, objective, chosen, measured, None));
    }
    let (scene, objective, chosen, mut report) = timed(
        log,
        |t| &mut t.lattice_phase_s,
        |log| {
            lattice_phase_stage(
                photo,
                fit_scene,
                objective,
                layout,
                chosen,
                opts,
                plan,
                crop_alignment,
                log,
            )
        },
    )?;
    if report.adopted {
        let measured = timed(
            log,
            |t| &mut t.quality_s,
            |_| quality_at(photo, &scene, &chosen, opts.seed),
        )?;
        return Ok(unchanged(scene, objective, chosen, measured, Some(report)));
    }
    let Some(found) = report.found.clone() else {
        return Ok(unchanged(scene, objective, chosen, measured, Some(report)));
    };
    let (moved_scene, moved, alignment, at) = timed(
        log,
        |t| &mut t.lattice_phase_s,
        |log| {
            at_phase(
                photo,
                &scene,
                &found,
                before,
                layout,
                opts,
                plan,
                *crop_alignment,
                log,
            )
        },
    )?;
    // The densities stay the phase's: the loss does not pin them (free, the orders'
    // refinement took a striped render's densities from the phase's 0.2 % off to 0.8 %,
    // `scripts/eval-colours.sh` photo 9).
    let held_densities = without_densities(layout);
    let ps = output_scene(&moved_scene, at.gain).prepare()?;
    let (read_again, orders_report) = timed(
        log,
        |t| &mut t.colour_order_s,
        |_| fit_colour_orders(photo, &ps, &moved, &held_densities, &at, opts.seed),
    )?;
    let Some(better) = read_again
        .filter(|b| b.terms.total <= chosen.terms.total * (1.0 + LATTICE_PHASE_LOSS_TOLERANCE))
    else {
        return Ok(unchanged(scene, objective, chosen, measured, Some(report)));
    };
    report.loss_after = better.terms.total;
    report.adopted = true;
    *crop_alignment = alignment;
    let measured = timed(
        log,
        |t| &mut t.quality_s,
        |_| quality_at(photo, &moved_scene, &better, opts.seed),
    )?;
    Ok(AfterOrders {
        scene: moved_scene,
        objective: moved,
        chosen: continued(&chosen, better),
        measured,
        phase: Some(report),
        orders: Some(orders_report),
    })
}

/// Stage 9a, where the one-colour answer's residual shows stripes or checks
/// (`residual.rs`) and no albedo is held: the yarns' colour orders read and fitted
/// (`colour_order.rs`, docs/fit.md §5d), and the quality measured again on an answer with
/// them. Elsewhere the answer and its quality stand.
#[allow(clippy::too_many_arguments)]
fn colour_orders_stage(
    photo: &Photo,
    scene: &Scene,
    objective: &Objective,
    layout: &Layout,
    chosen: Refined,
    measured: (Quality, Renders),
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<(Refined, Option<ColourOrderReport>, (Quality, Renders))> {
    let shows_stripes = measured.0.unexplained.iter().any(|u| u.what == "stripes");
    if !shows_stripes || opts.no_refine || !plan.read_draft || holds_an_albedo(&opts.hold) {
        return Ok((chosen, None, measured));
    }
    let ps = output_scene(scene, chosen.gain).prepare()?;
    let (better, report) = timed(
        log,
        |t| &mut t.colour_order_s,
        |_| fit_colour_orders(photo, &ps, objective, layout, &chosen, opts.seed),
    )?;
    let (answer, measured) = adopt(photo, scene, better, chosen, measured, opts.seed, log)?;
    Ok((answer, Some(report), measured))
}

/// Stage 9b: yarn widths below their cells, where the residual shows gaps between yarns
/// and neither width is held (`crate::gaps`, docs/fit.md §5e); the quality measured again
/// where they enter.
#[allow(clippy::too_many_arguments)]
fn gaps_stage(
    photo: &Photo,
    scene: &Scene,
    objective: &Objective,
    layout: &Layout,
    chosen: Refined,
    measured: (Quality, Renders),
    first_start: &FabricParams,
    opts: &FitOptions,
    plan: &Plan,
    log: &mut Log,
) -> Result<(Refined, Option<GapReport>, (Quality, Renders))> {
    let shows_gaps = measured.0.unexplained.iter().any(|u| u.what == "gaps");
    let widths = crate::gaps::free_widths(&opts.hold);
    if !shows_gaps || opts.no_refine || !plan.read_draft || widths.is_empty() {
        return Ok((chosen, None, measured));
    }
    let (better, report) = timed(
        log,
        |t| &mut t.gaps_s,
        |_| {
            let held: Vec<usize> = opts.hold.iter().map(|h| h.0).collect();
            let restart = crate::gaps::restart_from(first_start, &chosen.params);
            crate::gaps::fit_gaps(objective, layout, &chosen, &widths, &held, Some(&restart))
        },
    )?;
    let Some(better) = better else {
        return Ok((chosen, Some(report), measured));
    };
    let after = timed(
        log,
        |t| &mut t.quality_s,
        |_| quality_at(photo, scene, &better, opts.seed),
    )?;
    let (before, now) = (
        measured.0.spectrum_correlation,
        after.0.spectrum_correlation,
    );
    if now < before - crate::gaps::MAX_SPECTRUM_LOSS {
        let mut report = report;
        report.entered = false;
        report.reason = format!(
            "the widths lower the loss, but the crop's texture spectrum correlates {now:.2} with the photo's against {before:.2} without them: the gaps are not what the photo shows"
        );
        return Ok((chosen, Some(report), measured));
    }
    Ok((better, Some(report), after))
}

/// A late stage's answer where it has one, with the quality measured again on it; else
/// the answer and quality as they were.
fn adopt(
    photo: &Photo,
    scene: &Scene,
    better: Option<Refined>,
    chosen: Refined,
    measured: (Quality, Renders),
    seed: u64,
    log: &mut Log,
) -> Result<(Refined, (Quality, Renders))> {
    Ok(match better {
        Some(b) => {
            let q = timed(
                log,
                |t| &mut t.quality_s,
                |_| quality_at(photo, scene, &b, seed),
            )?;
            (b, q)
        }
        None => (chosen, measured),
    })
}

/// Stage 11: the answer moved along the gain–albedo line, which the photo cannot see, to
/// the gain nearest the prior's centre (`exposure.rs`, docs/fit.md §5g); the gain before
/// and after where it moved. Last, because every stage that fits the gain (the holds'
/// polish, the colour orders, the gaps) leaves it where its path put it.
fn gain_at_prior(
    objective: &Objective,
    layout: &Layout,
    chosen: Refined,
    log: &mut Log,
) -> Result<(Refined, Option<[f64; 2]>)> {
    Ok(
        match crate::exposure::at_prior(objective, layout, &chosen)? {
            Some(moved) => {
                log.say("gain at its prior", None, 0, moved.terms.total);
                let gains = [chosen.gain, moved.gain];
                (moved, Some(gains))
            }
            None => (chosen, None),
        },
    )
}

/// The fit's scene with the answer's gain in its exposure: the scene the answer renders
/// to the photo under.
fn output_scene(scene: &Scene, gain: f64) -> Scene {
    let mut out = scene.clone();
    out.image.exposure *= gain;
    out
}

/// [`quality`] of `answer` under the fit's scene at its gain.
fn quality_at(
    photo: &Photo,
    scene: &Scene,
    answer: &Refined,
    seed: u64,
) -> Result<(Quality, Renders)> {
    let ps = output_scene(scene, answer.gain).prepare()?;
    quality(photo, &ps, &answer.params, seed)
}

/// Whether `hold` fixes a k_d or k_s: the colour orders' stage rescales each system's
/// colour 0 and does not run then.
fn holds_an_albedo(hold: &[(usize, f64)]) -> bool {
    hold.iter().any(|&(i, _)| {
        matches!(
            CONTINUOUS[i].quantity,
            Quantity::Diffuse(_) | Quantity::Specular(_)
        )
    })
}

/// Stage 10: photo and render compared: SSIM of the whole view and of the crop,
/// phase-tolerant measures, and the poor-fit rule; and the renders they were measured on.
fn quality(
    photo: &Photo,
    ps: &PreparedScene,
    params: &FabricParams,
    seed: u64,
) -> Result<(Quality, Renders)> {
    let enc = ps.scene.image.encoding;
    let side = photo.side;
    let display = |p: [f32; 3]| encode(luminance(p.map(|v| v.clamp(0.0, 1.0))), enc) as f64;
    // Whole view, on fully covered pixels: the preview, area-averaged as the photo is.
    let n = QUALITY_SIDE;
    let preview = render_preview(params, ps, seed)?;
    let whole = |rgb: Vec<[f32; 3]>| {
        let s = preview.width as f64;
        Photo::from_linear(preview.width, rgb).area_resample([0.0, 0.0, s, s], n)
    };
    let img_rgb = whole(preview.rgb.clone());
    let coverage = whole(preview.coverage.iter().map(|&c| [c; 3]).collect());
    let mask: Vec<bool> = coverage.iter().map(|c| c[0] >= 1.0 - 1e-4).collect();
    let photo_whole = photo.area_resample([0.0, 0.0, side as f64, side as f64], n);
    let pw: Vec<f64> = photo_whole.iter().map(|&p| display(p)).collect();
    let rw: Vec<f64> = img_rgb.iter().map(|&p| display(p)).collect();
    let ssim_whole = ssim(&pw, &rw, n as usize, n as usize, Some(&mask));
    let residual_over_contrast = residual_over_contrast(&photo_whole, &img_rgb, &mask);
    // Crop, full resolution.
    let (cr, pc, rc) = display_crop(photo, ps, params, seed)?;
    let cs = 128u32.min(side) as usize;
    let ssim_crop = ssim(&pc, &rc, cs, cs, None);
    // One weave repeat, in pixels, bounds the shift.
    let pat = params.pattern.compile()?;
    let mm_per_yarn = 25.4 / params.warp.density.min(params.weft.density);
    let repeat_mm = mm_per_yarn * pat.warps().max(pat.wefts()) as f64;
    let px_per_mm = 1.0 / crate::spectrum::centre_mm_per_px(ps).unwrap_or(1.0);
    let reach = ((repeat_mm * px_per_mm).ceil() as usize).clamp(2, 12);
    let ssim_crop_best_shift = best_shift_ssim(&pc, &rc, cs, reach);
    let spectrum_correlation = if cs.is_power_of_two() {
        spectrum_correlation(&pc, &rc, cs)
    } else {
        f64::NAN
    };
    let crop_residual = crate::residual::Crop {
        photo: &pc,
        render: &rc,
        spectrum_correlation,
    };
    let unexplained = crate::residual::unexplained(
        &crate::residual::WholeView {
            n: n as usize,
            photo: &photo_whole,
            render: &img_rgb,
            mask: &mask,
        },
        &crop_residual,
    );
    let gap_depths = crate::residual::gap_depths(&crop_residual);
    // NaN counts as poor.
    let poor = !(residual_over_contrast <= POOR_RESIDUAL_OVER_CONTRAST)
        || !(spectrum_correlation >= POOR_SPECTRUM_CORRELATION);
    let warning = poor.then(|| {
        format!(
            "poor fit: the render's residual is {:.0} % of the photo's own contrast (threshold {:.0} %) and its texture spectrum correlates {:.2} with the photo's (threshold {:.2}); is this a photo of a woven fabric under this scene?",
            residual_over_contrast * 100.0,
            POOR_RESIDUAL_OVER_CONTRAST * 100.0,
            spectrum_correlation,
            POOR_SPECTRUM_CORRELATION
        )
    });
    let q = Quality {
        ssim_whole,
        ssim_crop,
        ssim_crop_best_shift,
        spectrum_correlation,
        residual_over_contrast,
        poor,
        lattice_found: true,
        warning,
        unexplained,
        gap_depths,
    };
    Ok((
        q,
        Renders {
            whole: preview,
            crop: cr,
        },
    ))
}

/// RMS of render − photo over the masked pixels (linear RGB), over the photo's RMS deviation
/// from its own mean there, floored at 5 % of that mean: a dark fabric is judged by its own
/// contrast, not by a tiny mean.
fn residual_over_contrast(photo: &[[f32; 3]], render: &[[f32; 3]], mask: &[bool]) -> f64 {
    let idx: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
    if idx.is_empty() {
        return f64::NAN;
    }
    let k = (idx.len() * 3) as f64;
    let mean: f64 = idx
        .iter()
        .flat_map(|&i| photo[i])
        .map(|v| v as f64)
        .sum::<f64>()
        / k;
    let (mut res, mut var) = (0.0, 0.0);
    for &i in &idx {
        for c in 0..3 {
            res += (render[i][c] as f64 - photo[i][c] as f64).powi(2);
            var += (photo[i][c] as f64 - mean).powi(2);
        }
    }
    let contrast = (var / k).sqrt().max(0.05 * mean).max(1e-6);
    (res / k).sqrt() / contrast
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The uncertainty of a part of a layout from the whole layout's evaluation is the
    /// Laplace approximation of that part's columns alone, the gain's included.
    #[test]
    fn the_uncertainty_of_a_part_is_its_columns_alone() {
        let layout = Layout {
            free: vec![0, 3, 5],
            gain: true,
        };
        let free = Layout {
            free: vec![0, 5],
            gain: true,
        };
        let row = |i: usize| -> Vec<f64> {
            let x = i as f64;
            vec![(0.3 * x).sin(), 0.0, (0.7 * x).cos(), 1.0 + 0.01 * x]
        };
        let ev = Evaluation {
            residuals: (0..40).map(|i| 1e-2 * (1.3 * i as f64).sin()).collect(),
            jacobian: Some((0..40).map(row).collect()),
            terms: crate::objective::Terms::default(),
        };
        let p = FabricParams::example_twill();
        let part = laplace_of_part(&layout, &free, &ev, &p, 1.2);
        let alone: Vec<Vec<f64>> = (0..40)
            .map(|i| {
                let r = row(i);
                vec![r[0], r[2], r[3]]
            })
            .collect();
        let direct = laplace(&free, &layout_values(&free, &p, 1.2), &ev.residuals, &alone);
        assert_eq!(format!("{part:?}"), format!("{direct:?}"));
        assert_eq!(part.params.len(), 3);
        assert_eq!(part.params[2].value, 1.2);
    }

    #[test]
    fn densities_at_a_bound_are_named_unless_held() {
        let mut p = FabricParams::example_twill();
        assert!(densities_at_bound(&p, &[]).is_empty());
        let range = fabric_model::param_table::CONTINUOUS[0].valid;
        p.warp.density = range.max;
        let named = densities_at_bound(&p, &[]);
        assert_eq!(named.len(), 1);
        assert!(named[0].starts_with("warp.density"), "{named:?}");
        assert!(densities_at_bound(&p, &[(0, range.max)]).is_empty());
        p.weft.density = range.min;
        assert_eq!(densities_at_bound(&p, &[]).len(), 2);
    }

    #[test]
    fn same_scene_tolerates_rounding_and_pixel_count() {
        let a = Scene::default_cylinder();
        let mut b = a.clone();
        b.camera.width = 3072;
        b.camera.height = 3072;
        assert!(same_scene(&a, &b));
        b.light.intensity *= 1.0 + 1e-12;
        assert!(same_scene(&a, &b));
        b.light.intensity *= 1.01;
        assert!(!same_scene(&a, &b));
    }
    /// A flat network starts any flat capture seen straight down, its crop cut where it
    /// covers the training crop's fabric; a cylinder's weights start only their own scene.
    #[test]
    fn a_flat_networks_crop_follows_the_captures_scale() {
        let views = ViewSpec::default();
        let plane =
            Scene::from_json_str(include_str!("../../../assets/scenes/plane.json")).unwrap();
        let cyl = Scene::default_cylinder();
        let same = net_crop_scale(&cyl, &views, &cyl, 1536).unwrap();
        assert!((same - 0.5).abs() < 1e-12);
        assert!(net_crop_scale(&cyl, &views, &plane, 3072).is_none());
        assert!(net_crop_scale(&plane, &views, &cyl, 3072).is_none());
        // Twice as far: twice the millimetres per pixel, so half the photo pixels.
        let mut far = plane.clone();
        far.camera.position[2] *= 2.0;
        let s = net_crop_scale(&plane, &views, &far, 3072).unwrap();
        assert!((s - 0.5).abs() < 0.01, "{s}");
        // A camera looking at the plane obliquely is no flat capture.
        let mut oblique = plane.clone();
        oblique.camera.position[0] = 0.05;
        assert!(net_crop_scale(&plane, &views, &oblique, 3072).is_none());
    }

    #[test]
    fn merge_keeps_the_better_point_and_both_counts() {
        let r = |loss: f64, n: u64| Refined {
            params: FabricParams::example_twill(),
            gain: 1.0 + loss,
            terms: crate::objective::Terms {
                total: loss,
                ..Default::default()
            },
            iterations: n,
            evaluations: n as usize * 2,
            warnings: vec![format!("w{n}")],
        };
        let m = merge(r(0.5, 3), r(0.7, 4));
        assert_eq!(m.terms.total, 0.5);
        assert_eq!((m.iterations, m.evaluations), (7, 14));
        assert_eq!(m.warnings, vec!["w3".to_string(), "w4".to_string()]);
        assert_eq!(merge(r(0.5, 3), r(0.2, 1)).terms.total, 0.2);
    }

    /// A 256² photo of the example twill on the default cylinder, the field of view narrowed
    /// `zoom` times, and its objective. At `zoom` 8 the view's centre shows yarns of several
    /// pixels as a phone photo does; the whole cylinder at 256² puts a yarn under a pixel,
    /// and the crop's texture is noise.
    fn twill_objective(zoom: f64) -> (Objective, FabricParams) {
        objective_of(zoom, FabricParams::example_twill())
    }

    /// As [`twill_objective`], for the fabric `truth`.
    fn objective_of(zoom: f64, truth: FabricParams) -> (Objective, FabricParams) {
        let mut s = photo_scene(&Scene::default_cylinder(), 256);
        s.image.exposure = 0.3;
        s.camera.fov_y_deg /= zoom;
        let ps = s.prepare().unwrap();
        let st = RenderSettings {
            width: 256,
            height: 256,
            ..RenderSettings::full(&ps, 16, 3)
        };
        let photo = Photo::from_linear(256, render(&truth, &ps, &st, None).unwrap().rgb);
        let settings = crate::objective::LossSettings {
            lf_size: 16,
            lf_spp: 64,
            crop_size: 128,
            crop_spp: 8,
            ..Default::default()
        };
        (
            Objective::new(&photo, &ps, settings, &truth, 1).unwrap(),
            truth,
        )
    }

    fn resolved_twill() -> (Objective, FabricParams) {
        twill_objective(8.0)
    }

    fn options<'a>() -> FitOptions<'a> {
        FitOptions {
            budget: Budget::Default,
            method: Method::GaussNewton,
            seed: 1,
            predictor: None,
            fit_gain: true,
            iterations: None,
            texture_weight: None,
            no_refine: false,
            rotation_deg: None,
            hold: Vec::new(),
            pattern: None,
            noise_level: None,
            lattice_densities: None,
            weave_family: None,
            weave_draft: None,
            truth: None,
            progress: None,
        }
    }

    /// A stage's log with no progress shown.
    fn quiet_log() -> Log<'static> {
        Log {
            progress: None,
            timings: Timings::default(),
            warnings: Vec::new(),
        }
    }

    #[test]
    fn the_restarts_run_where_the_texture_is_missed_and_keep_only_a_lower_loss() {
        let (obj, truth) = resolved_twill();
        let layout = default_layout(true);
        let plan = Budget::Default.plan();
        let mut log = quiet_log();
        let at_truth = refine(&obj, &layout, &truth, 1.0, Method::GaussNewton, 0, None).unwrap();
        let mut off = truth.clone();
        off.warp.density *= 1.05;
        off.weft.roughness = 0.03;
        let at = refine(&obj, &layout, &off, 1.0, Method::GaussNewton, 0, None).unwrap();
        let factor = crate::texture_restarts::TEXTURE_FLOOR_FACTOR;
        let floor = obj.texture_floor(&at.params, at.gain).unwrap();
        assert!(
            at.terms.texture > factor * floor,
            "{:?} floor {floor}",
            at.terms
        );
        let opts = options();
        let (r, report) =
            texture_restarts(&obj, &layout, at.clone(), None, &opts, &plan, &mut log).unwrap();
        let report = report.expect("the gate opens");
        assert!(
            report.adopted && r.terms.total < at.terms.total,
            "{report:?}"
        );
        assert!((r.params.warp.density / truth.warp.density - 1.0).abs() < 0.01);
        // At the truth the texture is explained, its term near its floor: nothing runs; nor
        // in `fast`.
        let floor = obj.texture_floor(&truth, at_truth.gain).unwrap();
        assert!(
            floor > 0.0 && at_truth.terms.texture < 2.0 * floor,
            "{:?} floor {floor}",
            at_truth.terms
        );
        let (r, report) = texture_restarts(
            &obj,
            &layout,
            at_truth.clone(),
            None,
            &opts,
            &plan,
            &mut log,
        )
        .unwrap();
        assert!(report.is_none() && r.params == at_truth.params);
        let fast = Budget::Fast.plan();
        let (_, report) =
            texture_restarts(&obj, &layout, at.clone(), None, &opts, &fast, &mut log).unwrap();
        assert!(report.is_none());
    }

    #[test]
    fn the_high_relief_start_keeps_the_answers_lattice_and_what_is_held() {
        let (obj, truth) = resolved_twill();
        let layout = without_gain(&default_layout(true));
        let plan = Budget::Default.plan();
        let mut log = quiet_log();
        let mut off = truth.clone();
        off.warp.density *= 1.01;
        let at = refine(&obj, &layout, &off, 1.0, Method::GaussNewton, 0, None).unwrap();
        let mut start = FabricParams::defaults(PatternSpec::Builtin(BuiltinPattern::Plain));
        start.warp.density = 40.0;
        let point = high_relief_start(&obj, &layout, &at, &start, &options(), &plan, &mut log)
            .expect("a start");
        let p = &point.params;
        assert_eq!(p.pattern, at.params.pattern);
        assert_eq!(
            [p.warp.density, p.weft.density],
            [at.params.warp.density, at.params.weft.density]
        );
        assert_eq!(
            [p.warp.heightfield_scale, p.weft.heightfield_scale],
            [HIGH_RELIEF; 2]
        );
        assert!(point.loss.is_finite() && point.iterations == plan.start_iterations);
        // A relief the user gave stays; with both given there is nothing to start.
        let warp = index_of(System::Warp, Quantity::HeightfieldScale);
        let weft = index_of(System::Weft, Quantity::HeightfieldScale);
        let one = FitOptions {
            hold: vec![(warp, 0.4)],
            ..options()
        };
        let point = high_relief_start(&obj, &layout, &at, &start, &one, &plan, &mut log).unwrap();
        assert_eq!(point.params.warp.heightfield_scale, 0.4);
        assert_eq!(point.params.weft.heightfield_scale, HIGH_RELIEF);
        let both = FitOptions {
            hold: vec![(warp, 0.4), (weft, 0.6)],
            ..options()
        };
        assert!(high_relief_start(&obj, &layout, &at, &start, &both, &plan, &mut log).is_none());
    }

    #[test]
    fn a_wrong_noise_level_is_restarted_unless_given() {
        let truth = FabricParams {
            noise_level: 5,
            ..FabricParams::example_twill()
        };
        let (obj, truth) = objective_of(8.0, truth);
        let layout = default_layout(true);
        let plan = Budget::Default.plan();
        let mut log = quiet_log();
        let off = FabricParams {
            noise_level: 1,
            ..truth.clone()
        };
        let at = refine(&obj, &layout, &off, 1.0, Method::GaussNewton, 0, None).unwrap();
        assert!(
            at.terms.texture > crate::texture_restarts::NOISE_LEVEL_GATE,
            "{:?}",
            at.terms
        );
        let (r, report) =
            texture_restarts(&obj, &layout, at.clone(), None, &options(), &plan, &mut log).unwrap();
        let report = report.expect("the gate opens");
        let levels = report
            .runs
            .iter()
            .filter(|(name, _, _)| name.starts_with("noise level"))
            .count();
        assert_eq!(levels, plan.start_noise_grid.len() - 1, "{report:?}");
        assert!(report.adopted, "{report:?}");
        assert_eq!(r.params.noise_level, truth.noise_level, "{report:?}");
        // A Q the user gave is not restarted.
        let given = FitOptions {
            noise_level: Some(1),
            ..options()
        };
        let (_, report) =
            texture_restarts(&obj, &layout, at.clone(), None, &given, &plan, &mut log).unwrap();
        let report = report.expect("the gate opens");
        assert!(report
            .runs
            .iter()
            .all(|(n, _, _)| !n.starts_with("noise level")));
    }

    #[test]
    fn the_density_scan_finds_a_warp_a_few_per_cent_off() {
        let (obj, truth) = resolved_twill();
        let layout = without_gain(&default_layout(true));
        let mut off = truth.clone();
        off.warp.density *= 1.05;
        let at = refine(&obj, &layout, &off, 1.0, Method::GaussNewton, 0, None).unwrap();
        let (loss, _, q) = density_scan(&obj, &layout, &at, &[], 8).expect("a lower loss");
        assert!(loss < at.terms.total);
        assert!(
            (q.warp.density / truth.warp.density - 1.0).abs() < 0.012,
            "{} against {}",
            q.warp.density,
            truth.warp.density
        );
        assert!((q.weft.density / truth.weft.density - 1.0).abs() < 0.012);
        // A held density is not scanned.
        let warp = index_of(System::Warp, Quantity::Density);
        let held = [(warp, off.warp.density)];
        if let Some((_, _, q)) = density_scan(&obj, &layout, &at, &held, 8) {
            assert_eq!(q.warp.density, off.warp.density);
        }
    }

    /// A reading whose lattice is the photo's moves the fitted densities there; a density
    /// the user held stays, and a lattice that explains the photo worse is not adopted.
    #[test]
    fn a_confirmed_reading_sets_the_densities_the_loss_does_not_reject() {
        let (obj, truth) = twill_objective(1.0);
        let layout = default_layout(true);
        let mut fitted = truth.clone();
        fitted.warp.density *= 1.03;
        fitted.weft.density *= 0.97;
        let chosen = refine(&obj, &layout, &fitted, 1.0, Method::GaussNewton, 0, None).unwrap();
        let reading = |scale: [f64; 2]| crate::draft::DraftReading {
            draft: fitted.pattern.compile().unwrap().draft().to_vec(),
            crossings: 1000,
            agreement: 1.0,
            density_scale: scale,
            phase: [0.0; 2],
            decisiveness: 0.9,
            densities: [fitted.warp.density, fitted.weft.density],
        };
        let right = reading([1.0 / 1.03, 1.0 / 0.97]);
        let gn = Method::GaussNewton;
        let (r, l) = adopt_read_lattice(&obj, &layout, chosen.clone(), &right, &[], gn).unwrap();
        assert!(l.adopted && l.loss < l.fitted_loss, "{l:?}");
        assert!((r.params.warp.density / truth.warp.density - 1.0).abs() < 1e-9);
        assert!((r.params.weft.density / truth.weft.density - 1.0).abs() < 1e-9);
        let warp = index_of(System::Warp, Quantity::Density);
        let held = [(warp, fitted.warp.density)];
        let (r, l) = adopt_read_lattice(&obj, &layout, chosen.clone(), &right, &held, gn).unwrap();
        assert!((r.params.warp.density / fitted.warp.density - 1.0).abs() < 1e-9);
        assert!(
            (l.densities[0] / fitted.warp.density - 1.0).abs() < 1e-9,
            "{l:?}"
        );
        assert!(
            (l.densities[1] / truth.weft.density - 1.0).abs() < 1e-9,
            "{l:?}"
        );
        let wrong = reading([1.06, 0.94]);
        let (r, l) = adopt_read_lattice(&obj, &layout, chosen.clone(), &wrong, &[], gn).unwrap();
        assert!(!l.adopted, "{l:?}");
        assert_eq!(r.params, chosen.params);
    }

    #[test]
    fn a_turned_sample_is_turned_back_and_an_upright_one_kept() {
        // A twill on the cylinder turned by 12° in its plane: the rotation search finds the
        // turn and applies it; the same twill upright stays unturned.
        let side = 1024u32;
        let scene = crate::photo::photo_scene(&Scene::default_cylinder(), side);
        let mut p = FabricParams::example_twill();
        p.warp.density = 110.0;
        p.weft.density = 90.0;
        let photo_of = |deg: f64| {
            let ps = with_rotation(&scene, deg).prepare().unwrap();
            crate::draft::tests::centre_photo_in(&p, &ps, side, 640)
        };
        let (turned, info, _) = sample_rotation(&photo_of(12.0), &scene, None, 45.0).unwrap();
        let info = info.unwrap();
        assert!(
            info.applied && (info.estimated_deg - 12.0).abs() < 1.0,
            "{info:?}"
        );
        let back = turned.surface.rotation_deg() - scene.surface.rotation_deg();
        assert!((back - info.estimated_deg).abs() < 1e-9, "{back}");
        let (_, info, _) = sample_rotation(&photo_of(0.0), &scene, None, 45.0).unwrap();
        assert!(!info.unwrap().applied);
    }

    /// A twill of very unequal densities (64 × 236 yarns/inch; a held-out render's
    /// parameters), upright: its peaks also line up turned by −12°, which the estimate takes
    /// for the sample's turn. The check fits it upright too, and the lower loss wins (at
    /// this size and budget, without FabricNet, both fits are poor and the turned one is
    /// lower; at 3072² with the default budget the upright one wins, docs/results.md).
    #[test]
    fn a_large_turn_the_estimate_takes_is_checked_against_the_upright_sample() {
        let p = FabricParams::from_json_str(
            r#"{"schema_version": 3, "pattern": "twill",
            "warp": {"density": 64.5578, "roughness": 0.6623, "diffuse": [0.0471, 0.7528, 0.6363],
                     "specular": [0.0969, 0.8050, 0.7080], "heightfield_scale": 1.0520, "max_inclination": 30.0},
            "weft": {"density": 236.1774, "roughness": 0.6238, "diffuse": [0.8431, 0.3978, 0.5324],
                     "specular": [0.9665, 0.8318, 0.8817], "heightfield_scale": 0.1074, "max_inclination": 30.0},
            "diffuse_blend": 0.2303, "noise_level": 2, "optical_thickness": 2.0}"#,
        )
        .unwrap();
        let side = 1024u32;
        let scene = Scene::default_cylinder();
        let ps = crate::photo::photo_scene(&scene, side).prepare().unwrap();
        let photo = crate::photo::rendered(&p, &ps);
        let opts = FitOptions {
            budget: Budget::Fast,
            ..options()
        };
        let r = fit(&photo, &scene, &opts).unwrap().report;
        let rot = r.rotation.expect("an estimate");
        let check = rot
            .checked
            .as_ref()
            .expect("a turn beyond the check's bound");
        assert!(rot.estimated_deg.abs() > TURN_CHECK_MIN_DEG, "{rot:?}");
        assert_eq!(
            check.kept,
            check.turned_loss <= check.unturned_loss,
            "{rot:?}"
        );
        assert_eq!(rot.applied, check.kept, "{rot:?}");
        assert_eq!(r.loss.total, check.turned_loss.min(check.unturned_loss));
        assert!(
            check.turned_loss != check.unturned_loss,
            "two different fits: {rot:?}"
        );
        assert!(r.timings.turn_check_s > 0.0);
        // A turn the user gives is not checked.
        let given = FitOptions {
            rotation_deg: Some(-12.0),
            no_refine: true,
            ..opts
        };
        let r = fit(&photo, &scene, &given).unwrap().report;
        assert!(r.rotation.unwrap().checked.is_none());
    }

    #[test]
    fn the_combs_lattices_read_a_draft_the_fit_took_for_a_built_in() {
        use fabric_model::pattern::same_up_to_shift;
        // A 6 × 3 draft whose columns differ (peaks at 1/6, 1/3 and 1/2 of the warps'
        // frequency), fitted as a satin at 2/3 of its warp density.
        let draft = vec![
            vec![0, 0, 1, 1, 0, 0],
            vec![0, 1, 0, 0, 1, 0],
            vec![1, 0, 0, 0, 0, 1],
        ];
        let mut p = FabricParams::example_twill();
        p.pattern = PatternSpec::Draft(draft.clone());
        p.warp.density = 150.0;
        p.weft.density = 110.0;
        // The centre the spectrum's patch and the reader look at.
        let (photo, ps) = crate::draft::tests::centre_photo_of(&p, 1536, 768);
        let mut fitted = p.clone();
        fitted.pattern = PatternSpec::Builtin(BuiltinPattern::Satin);
        fitted.warp.density *= 2.0 / 3.0;
        let reader = crate::draft::DraftReader::new(&photo, &ps, &fitted, MAX_READ_DRAFT, 1)
            .unwrap()
            .unwrap();
        let comb = patch_geometry(&ps, 0.0)
            .and_then(|g| photo_marginals(&photo, &ps, &g))
            .and_then(|m| crate::repeat_comb::repeat_comb(&m))
            .expect("a comb");
        let at = [fitted.warp.density, fitted.weft.density];
        let readings = read_at_comb_lattices(&reader, &comb, at, &[]).unwrap();
        let truth = [p.warp.density, p.weft.density];
        let found = readings.iter().any(|r| {
            let d = r.photo_densities();
            same_up_to_shift(&r.draft, &draft)
                && (0..2).all(|a| (d[a] / truth[a] - 1.0).abs() < 0.01)
        });
        assert!(
            found,
            "{:?}",
            readings
                .iter()
                .map(|r| (r.draft.clone(), r.photo_densities()))
                .collect::<Vec<_>>()
        );
        // A warp density given (`--hold`) stays: only the wefts' multiples are read.
        let held = [(index_of(System::Warp, Quantity::Density), 150.0)];
        for r in read_at_comb_lattices(&reader, &comb, at, &held).unwrap() {
            assert!((r.densities[0] - 150.0).abs() < 1e-9, "{:?}", r.densities);
        }
    }

    #[test]
    fn residual_over_contrast_judges_a_dark_fabric_by_its_contrast() {
        let mask = vec![true; 4];
        let dark = [[0.01f32; 3], [0.02; 3], [0.01; 3], [0.02; 3]];
        // A render off by a tenth of the photo's own contrast.
        let near: Vec<[f32; 3]> = dark.iter().map(|p| p.map(|v| v + 0.0005)).collect();
        let r = residual_over_contrast(&dark, &near, &mask);
        assert!((r - 0.1).abs() < 1e-3, "{r}");
        let flat = vec![[0.2f32; 3]; 4];
        assert!(residual_over_contrast(&dark, &flat, &mask) > 10.0);
    }
}
