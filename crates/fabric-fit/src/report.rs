//! What a fit reports (`report.json`): how each stage went, what the photo could tell, how good
//! the result looks, and, on a synthetic photo, how it compares with the truth.

use crate::novel::NovelViewError;
use crate::objective::{LossSettings, Terms};
use crate::optimise::Method;
use crate::register::Registration;
use crate::spectrum::DensityEstimate;
use crate::uncertainty::{Held, Uncertainty};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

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
    /// Q levels tried at the start's parameters before any refinement
    /// (`fit::refine_candidate`, through `fit::search_noise_level`).
    pub start_noise_grid: Vec<u32>,
    /// Q levels of the short runs from the start (`fit::noise_level_runs`), and their
    /// iterations (counted in `iterations`).
    pub start_noise_levels: Vec<u32>,
    /// A short run also at the start's own Q (FabricNet's), beside the grid's choice: on the
    /// held-out set it won once in 20, where the solved track found the same Q
    /// (docs/results.md), so only `best` spends it.
    pub start_at_own_level: bool,
    pub start_iterations: u64,
    pub polish_iterations: u64,
    /// Where the fitted lattice does not read as the chosen pattern, scan other lattices
    /// for a draft (`fit::read_at_other_lattices`; 9–70 s where it runs: `best` only).
    pub lattice_scan: bool,
    /// Stage 7b, the draft read from the photo at the fitted lattice (`fit::draft_candidate`;
    /// 0.3–0.6 s): another weave where it fits better, else the reading's lattice densities
    /// (`fit::adopt_read_lattice`): all but `fast`.
    pub read_draft: bool,
    /// Stage 7a, the camera registered again with the answer as the edge templates' fabric
    /// (`fit::register_again`): all but `fast`.
    pub reregister: bool,
    /// The model's texture crop lined up with the photo's pixels at the best head, before
    /// the tails, and again in a camera registered again (`fit::align_crop_at`).
    pub align_crop: bool,
    /// Where the answer's texture term is above `texture_restarts::TEXTURE_FLOOR_FACTOR`
    /// times its floor (`Objective::texture_floor`), its
    /// densities scanned and its yarns' roughness and relief restarted from a grid
    /// (`fit::texture_restarts`): all but `fast`.
    pub texture_restarts: bool,
    /// Stage 7c, the densities and the camera's distance from the yarn lattice's phase
    /// across the photo (`fit::lattice_phase_stage`, `lattice_phase.rs`): all but `fast`.
    pub lattice_phase: bool,
}

/// The densities and the camera's distance read from the yarn lattice's phase across the
/// photo (docs/fit.md §5f): what was found, and whether the answer took it.
#[derive(Clone, Debug, Serialize)]
pub struct LatticePhaseReport {
    /// What the crops gave; `None` where not even the nearest ones lined up.
    pub found: Option<crate::lattice_phase::PhaseFit>,
    /// The densities before (yarns per inch).
    pub densities_before: [f64; 2],
    /// The loss before and at the phase's densities and camera (the gain refined).
    pub loss_before: f64,
    pub loss_after: f64,
    /// Whether the answer took them.
    pub adopted: bool,
}

/// The restarts where the answer's texture term was above the gate (docs/fit.md §5,
/// "Restarts where the texture is missed").
#[derive(Clone, Debug, Serialize)]
pub struct TextureRestartReport {
    /// The answer's texture term, which opened the gate, its floor there
    /// (`Objective::texture_floor`), and its total loss.
    pub texture_before: f64,
    pub texture_floor: f64,
    pub loss_before: f64,
    /// Grid variants of the yarns' geometry judged (albedos solved on each one's basis
    /// images).
    pub variants: usize,
    /// The best grid variants by their basis loss, best first (at most
    /// `GRID_REPORTED`): name and loss.
    pub grid: Vec<(String, f64)>,
    /// The points given short runs (the best grid variant, the density scan's point, each
    /// other noise level, the start at high relief): name, loss before, loss after the
    /// short run.
    pub runs: Vec<(String, f64, f64)>,
    /// The short run refined to the end: the best other run, or the start at high relief
    /// where its own tail ended below the answer so far; its name and final loss.
    pub continued: Option<(String, f64)>,
    /// Whether a restart replaced the answer (its final loss is lower).
    pub adopted: bool,
}

/// Where the model's texture crop was moved to, relative to the photo's, the last time it
/// was lined up (docs/fit.md §2, "the crop lined up").
#[derive(Clone, Copy, Debug, Serialize)]
pub struct CropAlignment {
    /// The offset of best correlation, photo pixels (x right, y down).
    pub offset_px: [f64; 2],
    /// Normalised cross-correlation of the answer's crop render with the photo's, at the
    /// offset and at none.
    pub correlation: f64,
    pub correlation_at_zero: f64,
    /// Whether the crop moved there and the answer was refined again.
    pub moved: bool,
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
    /// Where a turn beyond [`crate::fit::TURN_CHECK_MIN_DEG`] was estimated: the fit
    /// turned and unturned, and which the loss kept.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checked: Option<TurnCheck>,
}

/// A large estimated turn checked against the sample as the scene has it: both fits'
/// final losses (docs/fit.md §2).
#[derive(Clone, Debug, Serialize)]
pub struct TurnCheck {
    pub turned_loss: f64,
    pub unturned_loss: f64,
    /// The turn stood: the turned fit's loss was the lower.
    pub kept: bool,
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
    /// Not refined beyond its short runs: its prior alone scored worse than another
    /// candidate's score (docs/fit.md §5).
    pub pruned: bool,
    /// The exchange of warp and weft appearance its short runs continued from, where one
    /// fitted better than the runs themselves (`swaps`, docs/fit.md §5).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub swap: Option<String>,
    /// Which start track the answer came from: the start's colours as they came, or its
    /// albedos solved at the best noise level (`fit::refine_head`).
    pub track: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Quality {
    pub ssim_whole: f64,
    pub ssim_crop: f64,
    pub ssim_crop_best_shift: f64,
    pub spectrum_correlation: f64,
    /// RMS of the whole view's residual (a 256-spp render, fabric pixels) over the photo's
    /// own contrast there (its RMS deviation from its mean, floored at 5 % of the mean).
    pub residual_over_contrast: f64,
    pub poor: bool,
    /// False when a fitted density ended at a bound of its range: the lattice was not found
    /// (then `poor` too).
    pub lattice_found: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
    /// What the residual shows that the model does not make (`residual.rs`); empty when
    /// nothing crosses its threshold.
    pub unexplained: Vec<crate::residual::Unexplained>,
    /// How far below its median the crop's darkest 2 % lie, photo and render (fractions of
    /// the median; `residual::gap_depths`): "gaps" is their difference above its threshold.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gap_depths: Option<[f64; 2]>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    pub register_s: f64,
    pub start_s: f64,
    pub spectrum_s: f64,
    pub refine_s: f64,
    pub noise_search_s: f64,
    /// Warp and weft appearance exchanged after the short runs (`swaps`).
    pub swap_s: f64,
    pub uncertainty_s: f64,
    /// Reading the draft from the photo and, where it differs, refining it (§5c).
    pub draft_s: f64,
    /// Reading the yarns' colour orders where the residual shows stripes (§5d).
    pub colour_order_s: f64,
    /// Fitting the yarn widths where the residual shows gaps between yarns (§5e).
    pub gaps_s: f64,
    /// The restarts where the texture was missed, where they ran (§5).
    pub texture_restarts_s: f64,
    /// The densities and camera from the lattice's phase (§5f).
    pub lattice_phase_s: f64,
    pub truth_s: f64,
    pub quality_s: f64,
    /// The other fit of a checked turn (turned or unturned, the one not kept).
    pub turn_check_s: f64,
    pub total_s: f64,
}

/// The weave draft read from the photo at the chosen candidate's lattice (docs/fit.md §5c).
#[derive(Clone, Debug, Serialize)]
pub struct DraftReport {
    /// The reading (its draft, crossings, agreement, lattice), when the view held enough
    /// crossings.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reading: Option<crate::draft::DraftReading>,
    /// What the reading was tried as: a built-in name, or "draft".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub candidate: Option<String>,
    /// The candidate's loss after its refinement, and that loss times its size's cost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// The loss it had to beat (the chosen built-in's).
    pub chosen_loss: f64,
    /// Whether the read draft replaced the chosen pattern.
    pub entered: bool,
    pub reason: String,
    /// Where the reading confirmed the chosen pattern: its lattice's densities tried in
    /// place of the fitted ones.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lattice: Option<ReadLattice>,
}

/// The yarns' colour orders read where the residual showed stripes (docs/fit.md §5d).
#[derive(Clone, Debug, Serialize)]
pub struct ColourOrderReport {
    /// Per system (warp, weft), the order read, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warp: Option<crate::colour_order::OrderReading>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weft: Option<crate::colour_order::OrderReading>,
    /// The loss with one colour per system, and with the orders (albedos solved).
    pub loss_without: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss_with: Option<f64>,
    /// The fall of the loss each further colour had to buy (relative).
    pub cost_per_colour: f64,
    /// Whether the orders entered the answer.
    pub entered: bool,
    pub reason: String,
}

/// The densities of a confirmed reading's lattice, tried at the chosen answer
/// (`fit::adopt_read_lattice`).
#[derive(Clone, Debug, Serialize)]
pub struct ReadLattice {
    /// The reading's densities (yarns/inch, warp and weft).
    pub densities: [f64; 2],
    /// The loss with them, and with the fitted ones.
    pub loss: f64,
    pub fitted_loss: f64,
    /// Whether they replaced the fitted densities.
    pub adopted: bool,
}

/// Which side of the fit is wrong, judged at the truth (docs/fit.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// The answer looks like the truth in the novel view.
    Agree,
    /// The answer looks different and the truth's loss is lower: the search missed it.
    Search,
    /// The answer looks different and its loss is lower: the objective prefers a wrong fabric.
    Objective,
}

/// The objective at the true parameters of a synthetic photo, beside the fit's answer.
#[derive(Clone, Debug, Serialize)]
pub struct TruthCheck {
    /// The objective at the truth (same photo, registration and rotation; the gain fitted
    /// alone when the fit fits one).
    pub loss: f64,
    pub terms: Terms,
    pub gain: f64,
    /// The fit's own loss, for comparison.
    pub fit_loss: f64,
    pub pattern_right: bool,
    /// Whether each system's colour order is the truth's up to a shift of the yarns (one
    /// colour each counting as the same order; the colours themselves aside).
    pub colour_orders_right: bool,
    pub noise_level_error: i64,
    /// Fitted − true per continuous parameter; densities as a relative error.
    pub errors: BTreeMap<String, f64>,
    /// Mean |error| over Table 2's parameters and Q, each over its Table 2 span (densities
    /// in log), as scripts/fitlib.py computes it.
    pub normalised_error: f64,
    pub novel_view: NovelViewError,
    pub verdict: Verdict,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub photo_side: u32,
    pub budget: Budget,
    pub method: Method,
    pub plan: Plan,
    pub registration: Registration,
    /// The camera registered again with the answer's fabric, where it moved (stage 7a).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub registration_again: Option<Registration>,
    /// The texture crop lined up with the photo's pixels, where the answer's render
    /// resembled the photo's crop pixel for pixel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub crop_alignment: Option<CropAlignment>,
    pub rotation: Option<RotationInfo>,
    /// The lens falloff fitted to a flat capture (stage 3b; docs/fit.md §3, "Vignetting of
    /// a flat photo"): the Gaussian σ in photo pixels written to `scene.json`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vignette_sigma_px: Option<f64>,
    pub start: StartInfo,
    pub candidates: Vec<CandidateReport>,
    /// The draft read from the photo and whether it entered the fit (docs/fit.md §5c).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub draft: Option<DraftReport>,
    /// The restarts where the answer missed the texture, where they ran (docs/fit.md §5).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub texture_restarts: Option<TextureRestartReport>,
    /// Stage 7c, where it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lattice_phase: Option<LatticePhaseReport>,
    /// The lattice's phase again with the colour orders in place, where they entered and it
    /// had not stood (`fit::phase_with_orders`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lattice_phase_again: Option<LatticePhaseReport>,
    /// Stage 11: the gain before and after the answer moved along the gain–albedo line to
    /// the prior's centre (`exposure.rs`, docs/fit.md §5g), where it moved.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain_at_prior: Option<[f64; 2]>,
    /// The yarns' colour orders, where the residual showed stripes (docs/fit.md §5d).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colour_orders: Option<ColourOrderReport>,
    /// The yarn widths, where the residual showed gaps between yarns (docs/fit.md §5e).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gaps: Option<crate::gaps::GapReport>,
    pub pattern: String,
    pub gain: f64,
    pub loss: Terms,
    pub quality: Quality,
    pub uncertainty: Option<Uncertainty>,
    pub held: Vec<Held>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthCheck>,
    pub timings: Timings,
    pub warnings: Vec<String>,
}
