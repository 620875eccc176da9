//! The exposure and the albedos: one direction the photo cannot see.
//!
//! Every pixel of the model is the gain times a sum of albedos times lobes (k_d · diffuse +
//! k_s · specular, per yarn colour; the sensor clamp is applied at the gain's level), so the
//! gain g and every albedo scaled by 1/g render the same photo, and the loss's data terms
//! are flat along that line. Only the gain's prior (centred on the scene's exposure,
//! `LossSettings::gain_prior_sigma`) tells the points apart, and it is weak: the fits left
//! the gain where the refinement's path put it, 0.92–0.97 on held-out renders of gain 1,
//! every albedo 3–10 % too bright and the novel view off by as much (docs/results.md, "the
//! gain at its prior"). [`at_prior`] moves the answer along that line to the prior's
//! centre, as far as the albedos' bounds allow: the maximum a posteriori point of the same
//! loss, at no cost to the fit to the photo.

use crate::error::Result;
use crate::objective::Objective;
use crate::optimise::Refined;
use crate::reparam::Layout;
use crate::uncertainty::Uncertainty;
use fabric_model::param_table::{Quantity, CONTINUOUS};
use fabric_model::params::ALBEDO_RANGE;
use fabric_model::FabricParams;

/// The loss's data terms may differ by at most this fraction between the two ends of the
/// line (f32 renders round the scaled albedos' products differently); more means
/// something in the render does not scale with the albedos (a background seen through
/// gaps), and the answer stays.
const MAX_DATA_CHANGE: f64 = 1e-4;

/// Every albedo of `p` (each system's colours too) times `s`.
pub fn scaled_albedos(p: &FabricParams, s: f64) -> FabricParams {
    // Within the range: the move that brings the largest albedo to the bound lands there
    // only up to rounding (1.0000000000000002 failed a held-out fit's last render).
    let scale = |v: f64| (v * s).clamp(ALBEDO_RANGE.min, ALBEDO_RANGE.max);
    let mut q = p.clone();
    for y in [&mut q.warp, &mut q.weft] {
        y.diffuse = y.diffuse.map(scale);
        y.specular = y.specular.map(scale);
        for c in &mut y.colours {
            c.diffuse = c.diffuse.map(scale);
            c.specular = c.specular.map(scale);
        }
    }
    q
}

/// The largest albedo of `p`.
fn max_albedo(p: &FabricParams) -> f64 {
    let mut max = 0.0f64;
    for y in [&p.warp, &p.weft] {
        let colours = std::iter::once((&y.diffuse, &y.specular))
            .chain(y.colours.iter().map(|c| (&c.diffuse, &c.specular)));
        for (kd, ks) in colours {
            max = kd.iter().chain(ks).fold(max, |m, &v| m.max(v));
        }
    }
    max
}

/// The gain nearest 1 (the prior's centre) that keeps every albedo of `p`, rescaled from
/// gain `gain`, within its bound.
pub fn gain_nearest_prior(p: &FabricParams, gain: f64) -> f64 {
    // Albedos scale by gain / g: for g below `gain` they grow, up to the bound.
    1.0f64
        .max(gain * max_albedo(p) / ALBEDO_RANGE.max)
        .min(gain.max(1.0))
}

/// `answer` moved along the gain–albedo line to the gain nearest the prior's centre, with
/// its loss there; `None` where it is there already, the layout does not fit the gain, or
/// the data terms are not the same at both ends (the render does not scale with the
/// albedos alone).
pub fn at_prior(
    objective: &Objective,
    layout: &Layout,
    answer: &Refined,
) -> Result<Option<Refined>> {
    if !layout.gain || !(answer.gain > 0.0) {
        return Ok(None);
    }
    let gain = gain_nearest_prior(&answer.params, answer.gain);
    if (gain - answer.gain).abs() < 1e-6 {
        return Ok(None);
    }
    let params = scaled_albedos(&answer.params, answer.gain / gain);
    let before = objective
        .evaluate(layout, &answer.params, answer.gain, false)?
        .terms;
    let after = objective.evaluate(layout, &params, gain, false)?.terms;
    let data = |t: &crate::objective::Terms| t.low_frequency + t.texture;
    if !((data(&after) - data(&before)).abs() <= MAX_DATA_CHANGE * data(&before)) {
        return Ok(None);
    }
    Ok(Some(Refined {
        params,
        gain,
        terms: after,
        iterations: answer.iterations,
        evaluations: answer.evaluations + 2,
        warnings: answer.warnings.clone(),
    }))
}

/// The uncertainty of an answer whose albedos were all scaled by `s` and its gain by 1/`s`
/// (their values and standard errors with them; the rest is the same point).
pub fn rescaled(mut u: Uncertainty, s: f64) -> Uncertainty {
    for p in &mut u.params {
        let albedo = CONTINUOUS.iter().any(|spec| {
            spec.name == p.name
                && matches!(spec.quantity, Quantity::Diffuse(_) | Quantity::Specular(_))
        });
        let k = if albedo {
            s
        } else if p.name == "gain" {
            1.0 / s
        } else {
            continue;
        };
        p.value *= k;
        p.std_error *= k;
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objective::LossSettings;
    use fabric_model::Scene;

    /// The move to the gain that brings the largest albedo to the bound stays in the
    /// range, whatever the rounding: at gain g the scale is g / (g · max), which for this
    /// albedo and gain takes it to 1.0000000000000002 in f64.
    #[test]
    fn the_albedos_scaled_to_the_bound_stay_in_range() {
        let (top, g) = (0.9962717060880326, 1.1439786115181159);
        let mut p = FabricParams::example_twill();
        p.warp.specular = [0.2, 0.5, top];
        let gain = gain_nearest_prior(&p, g);
        assert!(top * (g / gain) > 1.0, "the case rounds past the bound");
        let q = scaled_albedos(&p, g / gain);
        assert!(q.validate().is_ok());
        assert_eq!(q.warp.specular[2], ALBEDO_RANGE.max);
    }

    /// A render at exposure 1 taken as the photo, the answer its fabric with every albedo
    /// 5 % brighter at gain 1/1.05: the data terms are the same, and the answer comes back
    /// to the truth's albedos at gain 1 with a lower loss (the prior's term alone).
    #[test]
    fn the_gain_goes_to_the_prior_and_the_albedos_with_it() {
        let mut s = Scene::default_cylinder();
        s.camera.width = 256;
        s.camera.height = 256;
        let ps = s.prepare().unwrap();
        let truth = FabricParams::example_twill();
        let photo = crate::photo::rendered(&truth, &ps);
        let settings = LossSettings {
            lf_size: 16,
            lf_spp: 64,
            crop_size: 64,
            crop_spp: 4,
            ..LossSettings::default()
        };
        let obj = Objective::new(&photo, &ps, settings, &truth, 1).unwrap();
        let layout = crate::fit::default_layout(true);
        let bright = scaled_albedos(&truth, 1.05);
        let terms = obj
            .evaluate(&layout, &bright, 1.0 / 1.05, false)
            .unwrap()
            .terms;
        let answer = Refined {
            params: bright,
            gain: 1.0 / 1.05,
            terms,
            iterations: 0,
            evaluations: 1,
            warnings: Vec::new(),
        };
        let moved = at_prior(&obj, &layout, &answer)
            .unwrap()
            .expect("the gain moves");
        assert!((moved.gain - 1.0).abs() < 1e-12, "{}", moved.gain);
        for (a, b) in moved.params.warp.diffuse.iter().zip(&truth.warp.diffuse) {
            assert!((a - b).abs() < 1e-12, "{a} {b}");
        }
        assert!(moved.terms.total < answer.terms.total, "{:?}", moved.terms);
        assert!(at_prior(&obj, &layout, &moved).unwrap().is_none());
        // Without the gain in the layout nothing moves.
        let fixed = crate::fit::default_layout(false);
        assert!(at_prior(&obj, &fixed, &answer).unwrap().is_none());
    }

    /// The albedos' entries scale with the albedos, the gain's the other way, the rest stay.
    #[test]
    fn the_uncertainty_follows_the_move() {
        use crate::uncertainty::ParamUncertainty;
        let entry = |name: &str, value: f64| ParamUncertainty {
            name: name.into(),
            value,
            std_error: 0.1 * value,
            span: 1.0,
        };
        let u = Uncertainty {
            residual_sigma: 1.0,
            params: vec![
                entry("warp.diffuse[0]", 0.5),
                entry("warp.roughness", 0.3),
                entry("gain", 0.96),
            ],
            degenerate: Vec::new(),
        };
        let r = rescaled(u, 0.96);
        let v: Vec<(f64, f64)> = r.params.iter().map(|p| (p.value, p.std_error)).collect();
        assert!(
            (v[0].0 - 0.48).abs() < 1e-12 && (v[0].1 - 0.048).abs() < 1e-12,
            "{v:?}"
        );
        assert_eq!(v[1], (0.3, 0.1 * 0.3));
        assert!(
            (v[2].0 - 1.0).abs() < 1e-12 && (v[2].1 - 0.1).abs() < 1e-12,
            "{v:?}"
        );
    }

    /// Where the albedos would pass their bound, the gain stops short of 1.
    #[test]
    fn the_albedos_bound_the_move() {
        let mut p = FabricParams::example_twill();
        p.warp.diffuse = [0.9, 0.5, 0.5];
        let g = gain_nearest_prior(&p, 1.2);
        assert!((g - 1.08).abs() < 1e-12, "{g}");
        assert!(max_albedo(&scaled_albedos(&p, 1.2 / g)) <= ALBEDO_RANGE.max + 1e-12);
        assert_eq!(gain_nearest_prior(&p, 0.9), 1.0);
    }
}
