//! Gaps between yarns (docs/fit.md §5e): where the residual shows the photo's darkest pixels
//! far below the render's (`crate::residual`, "gaps"), each yarn system's width below its
//! cell is fitted, and enters the answer only where it lowers the loss by more than it costs.
//!
//! The widths are not in the default layout (the paper's yarns fill their cells, and a free
//! width would trade against the heightfield and the roughness on every photo). Here they
//! are freed with everything else: a scan over a few common widths gives the start (at a
//! width of 1 the gap has no extent, and its edge's derivative is not in the Jacobian:
//! docs/model.md), then Gauss–Newton refines all of them together.

use crate::error::Result;
use crate::objective::Objective;
use crate::optimise::{refine, Method, Refined};
use crate::reparam::Layout;
use fabric_model::param_table::{index_of, Quantity, System, CONTINUOUS};
use fabric_model::FabricParams;
use serde::Serialize;

/// The fall of the loss each fitted width must buy, relative to the loss without gaps: the
/// same price per added number's worth of structure as a colour order's colour pays
/// (`crate::colour_order::COLOUR_COST`), so that noise does not open gaps.
pub const WIDTH_COST: f64 = 0.02;

/// The widths the scan tries (both systems alike) for the refinement's start.
pub const WIDTH_STARTS: [f64; 4] = [0.9, 0.8, 0.7, 0.6];

/// Gauss–Newton iterations at each width of the scan, the widths held.
pub const SCAN_ITERATIONS: u64 = 4;

/// Gauss–Newton iterations of the refinement with free widths.
pub const GAP_ITERATIONS: u64 = 10;

/// How far the crop's log-spectrum correlation with the photo (`Quality`) may fall when the
/// widths enter: on real macro photos widths near 0.9 lowered the loss 8–10 % while the
/// correlation fell 0.87 → 0.72 and 0.91 → 0.85 (docs/results.md); gaps the photo has make
/// its texture closer, not further.
pub const MAX_SPECTRUM_LOSS: f64 = 0.02;

/// Widths at or above this are full: a refinement that ends there found no gap.
pub const FULL_WIDTH: f64 = 0.995;

/// What the stage tried and why its answer entered or not.
#[derive(Clone, Debug, Serialize)]
pub struct GapReport {
    /// The fitted widths (warp, weft), fractions of the cell.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub widths: Option<[f64; 2]>,
    /// The scan's start width.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_width: Option<f64>,
    /// The loss with yarns filling their cells, and with the fitted widths.
    pub loss_without: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss_with: Option<f64>,
    /// The fall of the loss each fitted width had to buy (relative).
    pub cost_per_width: f64,
    /// Whether the widths entered the answer.
    pub entered: bool,
    pub reason: String,
}

/// The width columns of the parameter vector (warp, weft) that `hold` leaves free.
pub fn free_widths(hold: &[(usize, f64)]) -> Vec<usize> {
    [System::Warp, System::Weft]
        .map(|s| index_of(s, Quantity::Width))
        .into_iter()
        .filter(|i| !hold.iter().any(|h| h.0 == *i))
        .collect()
}

/// `layout` with the width columns `widths` free too.
fn with_widths(layout: &Layout, widths: &[usize]) -> Layout {
    let mut free = layout.free.clone();
    free.extend_from_slice(widths);
    free.sort_unstable();
    free.dedup();
    Layout {
        free,
        gain: layout.gain,
    }
}

/// `p` with each of the columns `widths` at `w`.
fn at_width(p: &FabricParams, widths: &[usize], w: f64) -> FabricParams {
    let mut q = p.clone();
    for &i in widths {
        CONTINUOUS[i].set(&mut q, w);
    }
    q
}

/// The scan's second origin: the fit's first start (before any refinement explained the
/// gaps away) at the answer's pattern, densities and noise level.
pub fn restart_from(first_start: &FabricParams, answer: &FabricParams) -> FabricParams {
    let mut restart = first_start.clone();
    restart.pattern = answer.pattern.clone();
    restart.noise_level = answer.noise_level;
    restart.warp.density = answer.warp.density;
    restart.weft.density = answer.weft.density;
    restart
}

/// Fit the yarn widths `widths` (columns, from [`free_widths`]) from the answer `chosen`,
/// the columns `held` kept: the refined answer where the widths pay for themselves, and
/// the report either way.
pub fn fit_gaps(
    objective: &Objective,
    layout: &Layout,
    chosen: &Refined,
    widths: &[usize],
    held: &[usize],
    restart: Option<&FabricParams>,
) -> Result<(Option<Refined>, GapReport)> {
    let base = chosen.terms.total;
    let mut report = GapReport {
        widths: None,
        start_width: None,
        loss_without: base,
        loss_with: None,
        cost_per_width: WIDTH_COST,
        entered: false,
        reason: String::new(),
    };
    if widths.is_empty() {
        report.reason = "both widths are held".into();
        return Ok((None, report));
    }
    // The gain held at the answer's: the albedos and the gain trade freely (only the weak
    // prior and the sensor clamp tell them apart), and with the widths moving the whole
    // brightness the refinement let the gain drift to 0.8 on a render of gain 1, every
    // albedo 25 % too bright.
    let fixed_gain = Layout {
        free: layout.free.clone(),
        gain: false,
    };
    let (start_width, start) = scan_start(objective, &fixed_gain, chosen, widths, held, restart)?;
    report.start_width = Some(start_width);
    let free = with_widths(&fixed_gain, widths);
    let mut refined = refine(
        objective,
        &free,
        &start.params,
        start.gain,
        Method::GaussNewton,
        GAP_ITERATIONS,
        None,
    )?;
    // Judged as the answer was, its gain prior included.
    refined.terms = objective
        .evaluate(layout, &refined.params, refined.gain, false)?
        .terms;
    let fitted = [refined.params.warp.width, refined.params.weft.width];
    report.widths = Some(fitted);
    report.loss_with = Some(refined.terms.total);
    let narrow = fitted.iter().filter(|w| **w < FULL_WIDTH).count();
    let score = refined.terms.total + WIDTH_COST * base * narrow as f64;
    report.entered = narrow > 0 && score < base;
    report.reason = entry_reason(
        start_width,
        fitted,
        base,
        refined.terms.total,
        narrow,
        report.entered,
    );
    if !report.entered {
        return Ok((None, report));
    }
    let mut answer = refined;
    // A width that came back full is full, not a hair below it (then judged again).
    let full: Vec<usize> = widths
        .iter()
        .copied()
        .filter(|&i| CONTINUOUS[i].get(&answer.params) >= FULL_WIDTH)
        .collect();
    if !full.is_empty() {
        answer.params = at_width(&answer.params, &full, 1.0);
        answer.terms = objective
            .evaluate(layout, &answer.params, answer.gain, false)?
            .terms;
    }
    answer.iterations += chosen.iterations;
    answer.evaluations += chosen.evaluations;
    answer
        .warnings
        .splice(0..0, chosen.warnings.iter().cloned());
    Ok((Some(answer), report))
}

/// Why the widths entered or not, for the report.
fn entry_reason(
    start_width: f64,
    fitted: [f64; 2],
    base: f64,
    with: f64,
    narrow: usize,
    entered: bool,
) -> String {
    let [warp, weft] = fitted;
    let cost = WIDTH_COST * 100.0;
    if narrow == 0 {
        format!(
            "the refinement from widths of {start_width} went back to yarns that fill their cells"
        )
    } else if entered {
        format!(
            "widths {warp:.2} (warp) and {weft:.2} (weft) lower the loss from {base:.4e} to {with:.4e}, more than they cost ({cost:.0} % of the loss each)"
        )
    } else {
        format!(
            "widths {warp:.2} and {weft:.2} reach a loss of {with:.4e} against {base:.4e}: not enough to pay for them ({cost:.0} % of the loss each)"
        )
    }
}

/// The start of the refinement: for each width of [`WIDTH_STARTS`] (both systems alike),
/// from the answer and from `restart` (the fit's first start at the answer's pattern,
/// densities and Q), the parameters at that width with their albedos solved for it where
/// the loss prefers them (`albedo.rs`), then refined a few iterations with the widths held;
/// the lowest loss wins. The full-width answer has explained the gaps it could not make
/// with its other parameters (darker yarns, a deeper relief, another diffuse blend): at its
/// parameters a narrower yarn looks worse than a wide one, and a plain scan picked the
/// widest on every loose plain weave tried; the first start has not (docs/fit.md §5e).
/// The width started from, and the start.
fn scan_start(
    objective: &Objective,
    layout: &Layout,
    chosen: &Refined,
    widths: &[usize],
    held: &[usize],
    restart: Option<&FabricParams>,
) -> Result<(f64, Refined)> {
    let loss = |q: &FabricParams| -> Result<f64> {
        Ok(objective
            .evaluate(layout, q, chosen.gain, false)?
            .terms
            .total)
    };
    let mut best: Option<(f64, Refined)> = None;
    let origins: Vec<&FabricParams> = std::iter::once(&chosen.params).chain(restart).collect();
    for (origin, w) in origins.iter().flat_map(|o| WIDTH_STARTS.map(|w| (*o, w))) {
        let q = at_width(origin, widths, w);
        let q = match objective.solve_albedos(&q, chosen.gain, held) {
            Ok(solved) if loss(&solved)? < loss(&q)? => solved,
            _ => q,
        };
        let r = refine(
            objective,
            layout,
            &q,
            chosen.gain,
            Method::GaussNewton,
            SCAN_ITERATIONS,
            None,
        )?;
        if best
            .as_ref()
            .is_none_or(|b| r.terms.total < b.1.terms.total)
        {
            best = Some((w, r));
        }
    }
    Ok(best.expect("the scan tries a width"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objective::LossSettings;
    use crate::photo::Photo;
    use fabric_model::render::{render, RenderSettings, Window};

    /// A small cylinder photo of `t`, its objective, and `t` with full-width yarns as the
    /// fit's answer before the stage.
    fn stage_inputs(t: &FabricParams) -> (Objective, Refined) {
        let mut scene = fabric_model::Scene::default_cylinder();
        // About 10 pixels per yarn (a phone photo's 3072² shows 3 to 25): the gaps resolved.
        scene.camera.width = 512;
        scene.camera.height = 512;
        scene.image.exposure = 0.3;
        let ps = scene.prepare().unwrap();
        let st = RenderSettings {
            window: Window::full(&ps),
            width: 512,
            height: 512,
            spp: 16,
            seed: 3,
            clamp: None,
        };
        let photo = Photo::from_linear(512, render(t, &ps, &st, None).unwrap().rgb);
        let settings = LossSettings::default();
        let obj = Objective::new(&photo, &ps, settings, t, 1).unwrap();
        let mut full = t.clone();
        full.warp.width = 1.0;
        full.weft.width = 1.0;
        let layout = crate::fit::default_layout(false);
        let terms = obj.evaluate(&layout, &full, 1.0, false).unwrap().terms;
        let chosen = Refined {
            params: full,
            gain: 1.0,
            terms,
            iterations: 0,
            evaluations: 0,
            warnings: Vec::new(),
        };
        (obj, chosen)
    }

    fn loose_plain() -> FabricParams {
        let mut t = FabricParams::example_twill();
        t.pattern = fabric_model::params::PatternSpec::Builtin(fabric_model::BuiltinPattern::Plain);
        t.warp.density = 16.0;
        t.weft.density = 14.0;
        t
    }

    #[test]
    fn gaps_a_photo_shows_enter_with_their_widths() {
        let mut t = loose_plain();
        t.warp.width = 0.65;
        t.weft.width = 0.8;
        let (obj, chosen) = stage_inputs(&t);
        let layout = crate::fit::default_layout(false);
        let (answer, report) =
            fit_gaps(&obj, &layout, &chosen, &free_widths(&[]), &[], None).unwrap();
        assert!(report.entered, "{report:?}");
        let a = answer.unwrap();
        let at_truth = obj.evaluate(&layout, &t, 1.0, false).unwrap().terms.total;
        let report = format!(
            "{report:?}, loss at the truth {at_truth:.4e}, answer {:?}",
            a.params
        );
        assert!(a.terms.total < 0.5 * chosen.terms.total, "{report:?}");
        assert!((a.params.warp.width - 0.65).abs() < 0.05, "{report:?}");
        assert!((a.params.weft.width - 0.8).abs() < 0.05, "{report:?}");
    }

    #[test]
    fn yarns_that_fill_their_cells_open_no_gaps() {
        let (obj, chosen) = stage_inputs(&loose_plain());
        let layout = crate::fit::default_layout(false);
        eprintln!("terms at the truth {:?}", chosen.terms);
        let (answer, report) =
            fit_gaps(&obj, &layout, &chosen, &free_widths(&[]), &[], None).unwrap();
        assert!(answer.is_none() && !report.entered, "{report:?}");
    }

    #[test]
    fn held_widths_stay_out_of_the_layout() {
        let warp = index_of(System::Warp, Quantity::Width);
        let weft = index_of(System::Weft, Quantity::Width);
        assert_eq!(free_widths(&[]), vec![warp, weft]);
        assert_eq!(free_widths(&[(warp, 0.7)]), vec![weft]);
        let l = with_widths(
            &Layout {
                free: vec![0, weft, 23],
                gain: true,
            },
            &[warp, weft],
        );
        assert_eq!(l.free, vec![0, warp, weft, 23]);
        let p = at_width(&FabricParams::example_twill(), &[weft], 0.6);
        assert_eq!((p.warp.width, p.weft.width), (1.0, 0.6));
    }
}
