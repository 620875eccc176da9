//! Bounded parameters as unconstrained ones, so that the optimiser can step anywhere and every
//! iterate is a valid fabric: densities, roughness and optical thickness through a log-logit
//! (their effect is multiplicative), everything else through a logit on its valid range. The
//! overall gain is log-parameterised.

use fabric_model::param_table::{Quantity, CONTINUOUS};
use fabric_model::{FabricParams, CONTINUOUS_COUNT};

/// Which continuous parameters the optimiser moves (column indices of the Jacobian, in the
/// order of `CONTINUOUS_NAMES`) and whether the overall gain moves too (last coordinate).
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    pub free: Vec<usize>,
    pub gain: bool,
}

impl Layout {
    pub fn dim(&self) -> usize {
        self.free.len() + self.gain as usize
    }
    /// Names of the coordinates, as reported.
    pub fn names(&self) -> Vec<&'static str> {
        let mut n: Vec<&'static str> = self.free.iter().map(|&i| CONTINUOUS[i].name).collect();
        if self.gain {
            n.push("gain");
        }
        n
    }
}

fn sigmoid(u: f64) -> f64 {
    1.0 / (1.0 + (-u).exp())
}

/// The range the optimiser may move a parameter in: Table 2's range widened by a quarter on
/// each side (real fabrics stray a little beyond the paper's prior; far beyond it the model is
/// rarely what the photo shows, and degenerate directions would wander), within the valid
/// range. Parameters Table 2 does not sample keep their valid range, optical thickness up
/// to 50 (beyond, the yarn is opaque and nothing changes).
pub fn fit_bounds(i: usize) -> (f64, f64) {
    use fabric_model::param_table::Sampling;
    let spec = &CONTINUOUS[i];
    let (vlo, vhi) = (spec.valid.min, spec.valid.max);
    let (lo, hi) = match spec.table2 {
        Some(Sampling::Uniform(a, b)) => (a - 0.25 * (b - a), b + 0.25 * (b - a)),
        Some(Sampling::UniformSquared(a, b)) => ((0.75 * a).powi(2), b * b),
        None if spec.quantity == Quantity::OpticalThickness => (vlo, 50.0),
        None => (vlo, vhi),
    };
    (lo.max(vlo), hi.min(vhi))
}

/// (offset, lo, hi, log): θ = exp/id(lo + (hi − lo)·σ(u)) − offset.
fn transform(i: usize) -> (f64, f64, f64, bool) {
    let spec = &CONTINUOUS[i];
    let (lo, hi) = fit_bounds(i);
    match spec.quantity {
        Quantity::Density | Quantity::Roughness => (0.0, lo.ln(), hi.ln(), true),
        Quantity::OpticalThickness => (0.01, (lo + 0.01).ln(), (hi + 0.01).ln(), true),
        _ => (0.0, lo, hi, false),
    }
}

/// θ_i and dθ_i/du for one continuous parameter.
pub fn from_u(i: usize, u: f64) -> (f64, f64) {
    let (off, lo, hi, log) = transform(i);
    let s = sigmoid(u);
    let v = lo + (hi - lo) * s;
    let dv = (hi - lo) * s * (1.0 - s);
    let (blo, bhi) = fit_bounds(i);
    let clamp = |x: f64| x.clamp(blo, bhi);
    if log {
        let e = v.exp();
        (clamp(e - off), e * dv)
    } else {
        (clamp(v), dv)
    }
}

pub fn to_u(i: usize, theta: f64) -> f64 {
    let (off, lo, hi, log) = transform(i);
    let v = if log {
        (theta + off).max(1e-300).ln()
    } else {
        theta
    };
    let s = ((v - lo) / (hi - lo)).clamp(1e-9, 1.0 - 1e-9);
    (s / (1.0 - s)).ln()
}

/// Gain limits: a photo 1000× off is not a photo of this scene.
pub const GAIN_RANGE: (f64, f64) = (1e-3, 1e3);

/// Write the coordinates `u` into a copy of `base`; returns the parameters, the gain and the
/// chain factors dθ/du for every coordinate.
pub fn apply(
    layout: &Layout,
    base: &FabricParams,
    base_gain: f64,
    u: &[f64],
) -> (FabricParams, f64, Vec<f64>) {
    let mut v: [f64; CONTINUOUS_COUNT] = base.continuous();
    let mut chain = Vec::with_capacity(layout.dim());
    for (k, &i) in layout.free.iter().enumerate() {
        let (t, d) = from_u(i, u[k]);
        v[i] = t;
        chain.push(d);
    }
    let mut p = base.clone();
    p.set_continuous(&v);
    let gain = if layout.gain {
        let g = u[layout.free.len()].exp().clamp(GAIN_RANGE.0, GAIN_RANGE.1);
        chain.push(g);
        g
    } else {
        base_gain
    };
    (p, gain, chain)
}

/// The coordinates of a parameter set.
pub fn coordinates(layout: &Layout, p: &FabricParams, gain: f64) -> Vec<f64> {
    let v = p.continuous();
    let mut u: Vec<f64> = layout.free.iter().map(|&i| to_u(i, v[i])).collect();
    if layout.gain {
        u.push(gain.clamp(GAIN_RANGE.0, GAIN_RANGE.1).ln());
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_stays_in_range() {
        let p = FabricParams::example_twill();
        let v = p.continuous();
        for i in 0..CONTINUOUS_COUNT {
            let u = to_u(i, v[i]);
            let (t, d) = from_u(i, u);
            let (lo, hi) = fit_bounds(i);
            if !(lo..=hi).contains(&v[i]) {
                continue;
            }
            assert!((t - v[i]).abs() <= 1e-9 * (1.0 + v[i].abs()), "{i}");
            assert!(d.is_finite() && d > 0.0);
            let fd = (from_u(i, u + 1e-6).0 - from_u(i, u - 1e-6).0) / 2e-6;
            assert!((fd - d).abs() <= 1e-5 * (1.0 + d.abs()), "{i}: {fd} {d}");
            for far in [-1e6, -50.0, 50.0, 1e6, f64::MAX] {
                let (t, d) = from_u(i, far);
                assert!(
                    CONTINUOUS[i].valid.contains(t) && (lo..=hi).contains(&t) && d.is_finite(),
                    "{i} {far}: {t}"
                );
            }
        }
    }
}
