//! 1-D profiles of the loss through a known answer: is the objective lowest at the truth?
//!
//! Along each free parameter, the loss is evaluated on a grid around the truth (every other
//! parameter held there); the profile's minimum should sit at the truth, within the Laplace
//! standard error of that parameter or a stated tolerance. A minimum elsewhere is a bias of
//! the objective: the loss renders the model differently from how the photo was made
//! (docs/fit.md, "The objective at the truth").

use crate::error::Result;
use crate::objective::Objective;
use crate::reparam::{fit_bounds, Layout};
use crate::uncertainty::laplace;
use fabric_model::param_table::{Quantity, CONTINUOUS};
use fabric_model::FabricParams;
use serde::Serialize;

/// One parameter's profile.
#[derive(Clone, Debug, Serialize)]
pub struct Profile {
    pub name: String,
    pub truth: f64,
    /// The grid's values and their losses.
    pub values: Vec<f64>,
    pub losses: Vec<f64>,
    /// Where the (parabola-refined) minimum lies, minus the truth; densities relative.
    pub offset: f64,
    /// The Laplace standard error at the truth, in the same unit as `offset`.
    pub std_error: f64,
    /// The grid's step, in the same unit.
    pub step: f64,
}

impl Profile {
    /// The minimum is at the truth within `k` standard errors or one grid step.
    pub fn centred(&self, k: f64) -> bool {
        self.offset.abs() <= (k * self.std_error).max(self.step)
    }
}

/// The grid step of a parameter: `fraction` of its fit range (densities: of their value,
/// relative).
fn step(i: usize, truth: f64, fraction: f64) -> f64 {
    if CONTINUOUS[i].quantity == Quantity::Density {
        return fraction * 0.1 * truth;
    }
    let (lo, hi) = fit_bounds(i);
    fraction * (hi - lo)
}

/// Profiles through `truth` (with gain `gain`) along every coordinate of `layout` (the gain
/// excluded), `2·half + 1` points each, `fraction` of the range apart.
pub fn profiles(
    objective: &Objective,
    layout: &Layout,
    truth: &FabricParams,
    gain: f64,
    half: usize,
    fraction: f64,
) -> Result<Vec<Profile>> {
    let ev = objective.evaluate_exact(layout, truth, gain)?;
    let v0 = truth.continuous();
    let mut values0: Vec<f64> = layout.free.iter().map(|&i| v0[i]).collect();
    if layout.gain {
        values0.push(gain);
    }
    let u = laplace(
        layout,
        &values0,
        &ev.residuals,
        ev.jacobian.as_deref().unwrap_or(&[]),
    );
    let mut out = Vec::new();
    for (k, &i) in layout.free.iter().enumerate() {
        let h = step(i, v0[i], fraction);
        let (lo, hi) = fit_bounds(i);
        let mut values = Vec::new();
        let mut losses = Vec::new();
        for j in -(half as i64)..=half as i64 {
            let x = v0[i] + j as f64 * h;
            if x < lo || x > hi {
                continue;
            }
            let mut v = v0;
            v[i] = x;
            let mut p = truth.clone();
            p.set_continuous(&v);
            values.push(x);
            losses.push(objective.evaluate(layout, &p, gain, false)?.terms.total);
        }
        let at = argmin_parabola(&values, &losses);
        let density = CONTINUOUS[i].quantity == Quantity::Density;
        let rel = |d: f64| if density { d / v0[i] } else { d };
        out.push(Profile {
            name: CONTINUOUS[i].name.to_string(),
            truth: v0[i],
            offset: rel(at - v0[i]),
            std_error: rel(u.params[k].std_error),
            step: rel(h),
            values,
            losses,
        });
    }
    Ok(out)
}

/// The grid's minimum, refined by a parabola through it and its neighbours.
fn argmin_parabola(x: &[f64], y: &[f64]) -> f64 {
    let k = (0..y.len())
        .min_by(|&a, &b| y[a].total_cmp(&y[b]))
        .expect("a non-empty profile");
    if k == 0 || k + 1 == y.len() {
        return x[k];
    }
    let (a, b, c) = (y[k - 1], y[k], y[k + 1]);
    let d = a - 2.0 * b + c;
    if d <= 0.0 {
        return x[k];
    }
    let h = x[k + 1] - x[k];
    x[k] + 0.5 * h * (a - c) / d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parabola_finds_the_vertex() {
        let x: Vec<f64> = (0..7).map(|i| i as f64 * 0.5).collect();
        let y: Vec<f64> = x.iter().map(|v| (v - 1.3).powi(2) + 2.0).collect();
        assert!((argmin_parabola(&x, &y) - 1.3).abs() < 1e-12);
        // At the end of the grid the end stands.
        let y: Vec<f64> = x.iter().map(|v| -v).collect();
        assert_eq!(argmin_parabola(&x, &y), 3.0);
    }
}
