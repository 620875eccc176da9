//! What the photo can tell: a Laplace approximation at the solution. The covariance of the
//! coordinates is σ²(JᵀJ)⁻¹ with σ² the residual variance; each parameter's standard error
//! follows in its natural unit. A parameter whose error spans most of its range is not
//! constrained by the photo and is held at its default; of a pair that is degenerate (one can
//! trade for the other: k_d against the gain, k_s against roughness), the less constrained
//! member is held at its fitted value and the other carries the pair's effect.

use crate::reparam::Layout;
use fabric_model::param_table::CONTINUOUS;
use fabric_model::FabricParams;
use serde::Serialize;

/// A standard error above this fraction of the parameter's span is "not constrained".
pub const UNCONSTRAINED_FRACTION: f64 = 0.25;
/// A correlation above this (in absolute value) makes a pair degenerate.
pub const DEGENERATE_CORRELATION: f64 = 0.98;

#[derive(Clone, Debug, Serialize)]
pub struct ParamUncertainty {
    pub name: String,
    pub value: f64,
    /// Standard error in the parameter's unit (infinite where J has no information).
    pub std_error: f64,
    /// The span that `std_error` is compared with (Table 2 range, or the valid range).
    pub span: f64,
}

impl ParamUncertainty {
    /// Whether the render does not depend on the parameter here (J has no information on
    /// it): [`to_hold`] holds such a parameter at its fitted value.
    pub fn unseen(&self) -> bool {
        !self.std_error.is_finite()
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Held {
    pub name: String,
    pub value: f64,
    pub reason: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Uncertainty {
    pub residual_sigma: f64,
    pub params: Vec<ParamUncertainty>,
    /// Pairs with |correlation| > DEGENERATE_CORRELATION.
    pub degenerate: Vec<(String, String, f64)>,
}

/// Eigen-decomposition of a symmetric matrix by cyclic Jacobi rotations: (values, vectors as
/// columns).
pub fn symmetric_eigen(a: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = a.len();
    let mut m = a.to_vec();
    let mut v = vec![vec![0.0; n]; n];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..60 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i][j] * m[i][j])
            .sum();
        let diag: f64 = (0..n).map(|i| m[i][i] * m[i][i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                if m[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (mkp, mkq) = (m[k][p], m[k][q]);
                    m[k][p] = c * mkp - s * mkq;
                    m[k][q] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let (mpk, mqk) = (m[p][k], m[q][k]);
                    m[p][k] = c * mpk - s * mqk;
                    m[q][k] = s * mpk + c * mqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    ((0..n).map(|i| m[i][i]).collect(), v)
}

/// The span a parameter's error is judged against.
fn span(layout: &Layout, k: usize) -> f64 {
    if k >= layout.free.len() {
        return 1.0; // gain: an error of ±1 (100 %) means unknown
    }
    let spec = &CONTINUOUS[layout.free[k]];
    match spec.table2 {
        Some(fabric_model::param_table::Sampling::Uniform(a, b))
        | Some(fabric_model::param_table::Sampling::UniformSquared(a, b)) => (b - a).abs(),
        _ => (spec.valid.max - spec.valid.min).min(1.0f64.max(spec.default)),
    }
}

/// Laplace uncertainty from residuals and their Jacobian in natural units (columns as the
/// layout's coordinates), at values `values`.
pub fn laplace(
    layout: &Layout,
    values: &[f64],
    residuals: &[f64],
    jacobian: &[Vec<f64>],
) -> Uncertainty {
    let n = layout.dim();
    let m = residuals.len();
    let rss: f64 = residuals.iter().map(|r| r * r).sum();
    let sigma2 = rss / (m.saturating_sub(n).max(1)) as f64;
    // Scale columns to their spans so the eigenvalue cut is unit-free.
    let sp: Vec<f64> = (0..n).map(|k| span(layout, k)).collect();
    let mut a = vec![vec![0.0; n]; n];
    for row in jacobian {
        for i in 0..n {
            let ri = row[i] * sp[i];
            if ri == 0.0 {
                continue;
            }
            for j in 0..n {
                a[i][j] += ri * row[j] * sp[j];
            }
        }
    }
    let (ev, vecs) = symmetric_eigen(&a);
    let top = ev.iter().cloned().fold(0.0, f64::max);
    // Pseudo-inverse; directions the data does not see get an unbounded variance.
    let mut cov = vec![vec![0.0; n]; n];
    let mut blind = vec![false; n];
    for k in 0..n {
        let weak = ev[k].is_nan() || ev[k] <= 1e-12 * top || ev[k] <= 0.0;
        for i in 0..n {
            if weak {
                if vecs[i][k].abs() > 0.3 {
                    blind[i] = true;
                }
                continue;
            }
            for j in 0..n {
                cov[i][j] += vecs[i][k] * vecs[j][k] / ev[k];
            }
        }
    }
    let names = layout.names();
    let params = (0..n)
        .map(|i| ParamUncertainty {
            name: names[i].to_string(),
            value: values[i],
            std_error: if blind[i] {
                f64::INFINITY
            } else {
                (sigma2 * cov[i][i]).sqrt() * sp[i]
            },
            span: sp[i],
        })
        .collect();
    let mut degenerate = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let d = (cov[i][i] * cov[j][j]).sqrt();
            if d > 0.0 && !blind[i] && !blind[j] {
                let r = cov[i][j] / d;
                if r.abs() > DEGENERATE_CORRELATION {
                    degenerate.push((names[i].to_string(), names[j].to_string(), r));
                }
            }
        }
    }
    Uncertainty {
        residual_sigma: sigma2.sqrt(),
        params,
        degenerate,
    }
}

/// Which coordinates to hold, and why (indices into the layout).
pub fn to_hold(u: &Uncertainty) -> Vec<(usize, String, bool)> {
    let mut out: Vec<(usize, String, bool)> = Vec::new();
    for (i, p) in u.params.iter().enumerate() {
        let frac = p.std_error / p.span;
        if frac.is_nan() || frac > UNCONSTRAINED_FRACTION {
            // A parameter the render does not depend on here stays where it is: at its
            // default the render may depend on it again (optical thickness, saturated at
            // 7 on a held-out photo, raised the loss 25 % at 2), and the others would then
            // be moved to make up for it.
            let blind = p.unseen();
            out.push((
                i,
                if blind {
                    "not constrained by the photo: the render does not depend on it here; held at its fitted value".into()
                } else {
                    format!(
                        "not constrained by the photo: standard error {:.3} is {:.0} % of its span {:.3}",
                        p.std_error,
                        frac * 100.0,
                        p.span
                    )
                },
                !blind,
            ));
        }
    }
    for (a, b, r) in &u.degenerate {
        let ia = u.params.iter().position(|p| &p.name == a).unwrap();
        let ib = u.params.iter().position(|p| &p.name == b).unwrap();
        if out.iter().any(|o| o.0 == ia || o.0 == ib) {
            continue;
        }
        let fa = u.params[ia].std_error / u.params[ia].span;
        let fb = u.params[ib].std_error / u.params[ib].span;
        let (held, other) = if fa >= fb { (ia, ib) } else { (ib, ia) };
        out.push((
            held,
            format!(
                "degenerate with {} (correlation {r:+.3}): held at its fitted value, {} carries both",
                u.params[other].name, u.params[other].name
            ),
            false,
        ));
    }
    out.sort_by_key(|o| o.0);
    out
}

/// Holding `hold` (from [`to_hold`]): the layout without those coordinates, and what is
/// reported for each. A coordinate held "to default" is set to its default in `params` (the
/// gain to 1); the others stay at their fitted values.
pub fn apply_holds(
    layout: &Layout,
    hold: &[(usize, String, bool)],
    params: &mut FabricParams,
    gain: &mut f64,
) -> (Layout, Vec<Held>) {
    let names = layout.names();
    let mut held = Vec::new();
    for (k, why, to_default) in hold {
        let value = match layout.free.get(*k) {
            Some(&pi) => {
                if *to_default {
                    CONTINUOUS[pi].set(params, CONTINUOUS[pi].default);
                }
                CONTINUOUS[pi].get(params)
            }
            None => {
                if *to_default {
                    *gain = 1.0;
                }
                *gain
            }
        };
        held.push(Held {
            name: names[*k].to_string(),
            value,
            reason: why.clone(),
        });
    }
    let is_held = |k: usize| hold.iter().any(|h| h.0 == k);
    let free = Layout {
        free: layout
            .free
            .iter()
            .enumerate()
            .filter(|&(k, _)| !is_held(k))
            .map(|(_, &i)| i)
            .collect(),
        gain: layout.gain && !is_held(layout.free.len()),
    };
    (free, held)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_reconstructs() {
        let a = vec![
            vec![4.0, 1.0, 0.5],
            vec![1.0, 3.0, 0.2],
            vec![0.5, 0.2, 1.0],
        ];
        let (e, v) = symmetric_eigen(&a);
        for i in 0..3 {
            for j in 0..3 {
                let r: f64 = (0..3).map(|k| v[i][k] * e[k] * v[j][k]).sum();
                assert!((r - a[i][j]).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn a_column_of_zeros_and_a_duplicated_column_are_flagged() {
        // Three coordinates: the first informative, the second blind, the third a copy of
        // the first (a perfect trade-off).
        let layout = Layout {
            free: vec![0, 1, 2],
            gain: false,
        };
        let jac: Vec<Vec<f64>> = (0..50)
            .map(|i| {
                let x = (i as f64 * 0.37).sin();
                vec![x, 0.0, x * 1.0001 + 1e-3 * (i as f64).cos()]
            })
            .collect();
        let res: Vec<f64> = (0..50).map(|i| 1e-3 * (i as f64 * 1.7).sin()).collect();
        let u = laplace(&layout, &[1.0, 2.0, 3.0], &res, &jac);
        let hold = to_hold(&u);
        // The blind one stays at its fitted value.
        assert!(hold.iter().any(|h| h.0 == 1 && !h.2), "{hold:?}");
        assert!(!u.degenerate.is_empty(), "{u:?}");
    }

    #[test]
    fn holds_leave_the_layout_and_defaults_are_applied() {
        let layout = Layout {
            free: vec![0, 1, 2],
            gain: true,
        };
        let mut p = FabricParams::example_twill();
        let before = p.continuous();
        let mut gain = 1.7;
        let hold = vec![
            (1, "blind".to_string(), true),
            (2, "degenerate".to_string(), false),
            (3, "gain".to_string(), true),
        ];
        let (free, held) = apply_holds(&layout, &hold, &mut p, &mut gain);
        assert_eq!(free.free, vec![0]);
        assert!(!free.gain);
        assert_eq!(gain, 1.0);
        let after = p.continuous();
        assert_eq!(after[1], CONTINUOUS[1].default);
        assert_eq!(after[2], before[2]);
        assert_eq!(after[0], before[0]);
        let names: Vec<&str> = held.iter().map(|h| h.name.as_str()).collect();
        assert_eq!(names, vec![CONTINUOUS[1].name, CONTINUOUS[2].name, "gain"]);
        assert_eq!(held[0].value, CONTINUOUS[1].default);
    }
}
