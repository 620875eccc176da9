//! The fabric BRDF (the paper's Eqs. 1–4), generic over [`Real`].
//!
//! Directions are unit vectors in any common frame: `wi` toward the light, `wo` toward the
//! camera, `macro_n` the macroscopic normal ω_m, `yarn_n` the (scaled) yarn normal, `yarn_t` the
//! (scaled) yarn tangent. All cosines are with ω_m.

use crate::real::{Real, V3};
use std::f64::consts::PI;

/// Optical depth beyond which `1 − e^(−TρX)` is 1 to within e^-40: taking the constant there
/// keeps the derivative finite when X blows up at grazing angles (∞·0 would be NaN).
const SATURATED_DEPTH: f64 = 40.0;

/// Directions closer to the macro surface than this cosine (an angle of 1e-9 rad) see no
/// specular: there c_i·c_o would underflow, and a thin layer's f_r ∝ Tρ/(c_i c_o) reaches
/// absurd values that no pixel (weighted by c_i) can show.
pub const MIN_COSINE: f64 = 1e-9;

/// Microflake lobe parameters.
#[derive(Clone, Copy, Debug)]
pub struct Microflake<R> {
    /// Roughness α (> 0).
    pub alpha: R,
    /// Optical thickness Tρ (≥ 0).
    pub optical_thickness: R,
}

/// ωᵀSω for S = diag(1, 1, α²) in the frame whose z axis is `t`: 1 − (1 − α²)(ω·t)².
#[inline]
fn quad_s<R: Real>(w: V3<R>, t: V3<R>, alpha: R) -> R {
    let c = w.dot(t);
    R::one() - (R::one() - alpha * alpha) * c * c
}

/// D(ω) = 1 / (π α q²), q = ωᵀS⁻¹ω = 1 − c² + c²/α² (Eq. 3).
#[inline]
pub fn flake_distribution<R: Real>(w: V3<R>, t: V3<R>, alpha: R) -> R {
    let c = w.dot(t);
    let c2 = c * c;
    let q = R::one() - c2 + c2 / (alpha * alpha);
    R::one() / ((alpha * q * q).scale(PI))
}

/// σ(ω) = √(ωᵀSω): projected area of the flakes seen from ω (Eq. 3). Never below α.
#[inline]
pub fn projected_area<R: Real>(w: V3<R>, t: V3<R>, alpha: R) -> R {
    let q = quad_s(w, t, alpha);
    // Round-off can push 1 − (1 − α²)c² a hair below α² when |c| ≈ 1.
    if q.value() < 1e-30 {
        alpha
    } else {
        q.sqrt()
    }
}

/// The specular lobe per unit k_s and U_s: D(h)·G/(4 cos_i cos_o) (Eqs. 1–2), in the stable
/// form D(h)·(1 − e^(−TρX)) / (4(σ_i c_o + σ_o c_i)) with X = (σ_i c_o + σ_o c_i)/(c_i c_o).
/// Zero where either direction is on or below the macro surface.
pub fn specular_lobe<R: Real>(
    wi: V3<R>,
    wo: V3<R>,
    macro_n: V3<R>,
    yarn_t: V3<R>,
    lobe: Microflake<R>,
) -> R {
    let ci = wi.dot(macro_n);
    let co = wo.dot(macro_n);
    if ci.value() < MIN_COSINE || co.value() < MIN_COSINE {
        return R::zero();
    }
    let h = wi.plus(wo).normalize_or(macro_n);
    let alpha = lobe.alpha;
    let d = flake_distribution(h, yarn_t, alpha);
    let si = projected_area(wi, yarn_t, alpha);
    let so = projected_area(wo, yarn_t, alpha);
    let denom = si * co + so * ci; // > 0: σ ≥ α > 0 and both cosines positive
    let cico = ci * co;
    // Optical depth Tρ·X; once it is deep the layer is opaque and the factor is exactly 1.
    let depth_value = lobe.optical_thickness.value() * denom.value() / cico.value();
    let absorbed = if depth_value > SATURATED_DEPTH || !depth_value.is_finite() {
        R::one()
    } else if depth_value < 0.25 {
        -(-(lobe.optical_thickness * denom / cico)).expm1()
    } else {
        // No cancellation once the depth is not small; exp is cheaper than expm1.
        R::one() - (-(lobe.optical_thickness * denom / cico)).exp()
    };
    d * absorbed / denom.scale(4.0)
}

/// The diffuse term times cos_i (Eq. 4 as published implementations use it, see
/// docs/model.md): (w⟨ω_i·ω_n⟩⁺ + (1 − w)⟨ω_i·ω_m⟩⁺)/π, per unit k_d. Multiplying by cos_i
/// removes the division that makes the BRDF itself unbounded at grazing light.
pub fn diffuse_cosine<R: Real>(wi: V3<R>, macro_n: V3<R>, yarn_n: V3<R>, blend: R) -> R {
    let ci = wi.dot(macro_n);
    if ci.value() <= 0.0 {
        return R::zero();
    }
    let cn = wi.dot(yarn_n).pos();
    (blend * cn + (R::one() - blend) * ci).scale(1.0 / PI)
}

/// The BRDF f_r split into its two terms, per RGB channel (the `fabricfit brdf` command).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BrdfValue {
    pub specular: [f64; 3],
    pub diffuse: [f64; 3],
}

impl BrdfValue {
    pub fn total(&self) -> [f64; 3] {
        [0, 1, 2].map(|c| self.specular[c] + self.diffuse[c])
    }
}

/// `v / |v|`, exact for any finite non-zero vector: scaled by its largest component first, so
/// that neither tiny (1e-200) nor huge (1e200) lengths underflow or overflow. `None` for an
/// exact zero or a non-finite component.
pub fn unit_direction(v: [f64; 3]) -> Option<[f64; 3]> {
    let m = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if m == 0.0 || !m.is_finite() || v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let s = v.map(|x| x / m);
    let l = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
    Some(s.map(|x| x / l))
}

/// Evaluate f_r (per steradian, no cosine) for one yarn frame used as given: no heightfield
/// scaling and no noise (U_s = 1). Inputs need not be normalised (see [`unit_direction`]);
/// a zero or non-finite vector gives f_r = 0.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_brdf(
    wi: [f64; 3],
    wo: [f64; 3],
    macro_n: [f64; 3],
    yarn_n: [f64; 3],
    yarn_t: [f64; 3],
    diffuse: [f64; 3],
    specular: [f64; 3],
    alpha: f64,
    optical_thickness: f64,
    blend: f64,
) -> BrdfValue {
    let unit = |v: [f64; 3]| V3::<f64>::from_f64(unit_direction(v).unwrap_or([0.0; 3]));
    let (wi, wo, m, n, t) = (
        unit(wi),
        unit(wo),
        unit(macro_n),
        unit(yarn_n),
        unit(yarn_t),
    );
    let ci = wi.dot(m);
    let co = wo.dot(m);
    // The normal-mapped diffuse f_r grows as 1/c_i toward the horizon: below MIN_COSINE both
    // terms are 0, as the specular already is, so no direction gives an overflowing value.
    if ci < MIN_COSINE || co < MIN_COSINE {
        return BrdfValue {
            specular: [0.0; 3],
            diffuse: [0.0; 3],
        };
    }
    let spec = specular_lobe(
        wi,
        wo,
        m,
        t,
        Microflake {
            alpha,
            optical_thickness,
        },
    );
    let diff = diffuse_cosine(wi, m, n, blend) / ci;
    BrdfValue {
        specular: specular.map(|k| k * spec),
        diffuse: diffuse.map(|k| k * diff),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::real::{Dual64, Real};

    fn v(x: f64, y: f64, z: f64) -> V3<f64> {
        V3::new(x, y, z).normalize_or(V3::new(0.0, 0.0, 1.0))
    }
    fn lobe(alpha: f64, tau: f64) -> Microflake<f64> {
        Microflake {
            alpha,
            optical_thickness: tau,
        }
    }

    /// Eqs. 1–3 exactly as printed (matrices, no simplification), for comparison.
    fn literal_specular(wi: [f64; 3], wo: [f64; 3], t: [f64; 3], alpha: f64, tau: f64) -> f64 {
        let norm = |a: [f64; 3]| {
            let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            [a[0] / l, a[1] / l, a[2] / l]
        };
        let (wi, wo, t) = (norm(wi), norm(wo), norm(t));
        // Build an orthonormal frame (u, v, t) and S' = R^T diag(1,1,α²) R.
        let a = if t[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let u = norm(cross(a, t));
        let vv = cross(t, u);
        let rows = [u, vv, t];
        let diag = [1.0, 1.0, alpha * alpha];
        let quad = |w: [f64; 3], inv: bool| -> f64 {
            (0..3)
                .map(|r| {
                    let p: f64 = (0..3).map(|c| rows[r][c] * w[c]).sum();
                    p * p * if inv { 1.0 / diag[r] } else { diag[r] }
                })
                .sum()
        };
        let h = norm([wi[0] + wo[0], wi[1] + wo[1], wi[2] + wo[2]]);
        let q = quad(h, true);
        let d = 1.0 / (PI * alpha * q * q);
        let lam = |w: [f64; 3]| quad(w, false).sqrt() / w[2];
        let l = lam(wi) + lam(wo);
        let g = (1.0 - (-tau * l).exp()) / l;
        d * g / (4.0 * wi[2] * wo[2])
    }

    #[test]
    fn specular_matches_literal_equations() {
        let cases = [
            (
                [0.3, 0.1, 0.9],
                [-0.2, 0.4, 0.8],
                [0.0, 1.0, 0.0],
                0.25,
                2.0,
            ),
            ([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], 0.5, 1.0),
            (
                [0.5, -0.5, 0.3],
                [0.1, 0.2, 0.9],
                [0.3, 0.9, -0.2],
                0.05,
                7.0,
            ),
            ([0.9, 0.0, 0.1], [-0.9, 0.1, 0.2], [1.0, 0.0, 0.1], 1.0, 0.1),
        ];
        for (wi, wo, t, a, tau) in cases {
            let tt = v(t[0], t[1], t[2]);
            let ours = specular_lobe(
                v(wi[0], wi[1], wi[2]),
                v(wo[0], wo[1], wo[2]),
                v(0.0, 0.0, 1.0),
                tt,
                lobe(a, tau),
            );
            let lit = literal_specular(wi, wo, t, a, tau);
            assert!(
                (ours - lit).abs() <= 1e-12 * lit.abs().max(1.0),
                "{ours} vs {lit}"
            );
        }
    }

    #[test]
    fn hand_computed_value_at_normal_incidence() {
        // wi = wo = n = z, t = y: h = z, c = 0 ⇒ q = 1, D = 1/(πα); σ = 1 both ways;
        // X = 2 ⇒ f = (1 − e^(−2τ)) / (πα · 4 · 2).
        let z = v(0.0, 0.0, 1.0);
        let (a, tau) = (0.25, 2.0);
        let f = specular_lobe(z, z, z, v(0.0, 1.0, 0.0), lobe(a, tau));
        let expect = (1.0 - (-2.0f64 * tau).exp()) / (PI * a * 8.0);
        assert!((f - expect).abs() < 1e-14);
        // Diffuse at normal incidence: (w·1 + (1 − w)·1)/π.
        assert!((diffuse_cosine(z, z, z, 0.3) - 1.0 / PI).abs() < 1e-15);
    }

    #[test]
    fn diffuse_normal_mapping() {
        let m = v(0.0, 0.0, 1.0);
        let n = v(1.0, 0.0, 1.0); // yarn normal tilted 45° toward +x
        let wi = v(1.0, 0.0, 1.0);
        let w = 0.6;
        let expect = (w * 1.0 + (1.0 - w) * (0.5f64).sqrt()) / PI;
        assert!((diffuse_cosine(wi, m, n, w) - expect).abs() < 1e-14);
        // Light behind the yarn normal: only the plain Lambertian part remains.
        let wi2 = v(-1.0, 0.0, 0.2);
        let expect2 = (1.0 - w) * wi2.z / PI;
        assert!((diffuse_cosine(wi2, m, n, w) - expect2).abs() < 1e-14);
    }

    #[test]
    fn specular_is_symmetric_and_nonnegative() {
        let mut s = 1u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let wi = v(rnd(), rnd(), rnd().abs() + 1e-3);
            let wo = v(rnd(), rnd(), rnd().abs() + 1e-3);
            let t = v(rnd(), rnd(), rnd());
            let l = lobe(1e-3 + rnd().abs(), rnd().abs() * 20.0);
            let m = v(0.0, 0.0, 1.0);
            let a = specular_lobe(wi, wo, m, t, l);
            let b = specular_lobe(wo, wi, m, t, l);
            assert!(a.is_finite() && a >= 0.0);
            assert!((a - b).abs() <= 1e-12 * a.max(1.0));
        }
    }

    #[test]
    fn hard_cases_stay_finite_with_finite_derivatives() {
        type D = Dual64<3>;
        let m = V3::<D>::from_f64([0.0, 0.0, 1.0]);
        let grazing = [1e-9, 1e-6, 1e-3];
        for &g in &grazing {
            for &alpha in &[1e-3, 0.5, 1.0] {
                for &tau in &[0.0, 1e-9, 2.0, 1e3] {
                    let dirs = [
                        ([1.0, 0.0, g], [0.0, 0.0, 1.0]),
                        ([0.0, 0.0, 1.0], [-1.0, 0.0, g]),
                        ([1.0, 0.0, g], [-1.0, 0.0, g]), // h degenerate-ish: h ≈ z
                        ([1.0, 0.0, g], [1.0, 0.0, g]),
                    ];
                    for (wi, wo) in dirs {
                        let wi = V3::<D>::from_f64(wi).normalize_or(m);
                        let wo = V3::<D>::from_f64(wo).normalize_or(m);
                        let t = V3::<D>::from_f64([0.0, 1.0, 0.0]);
                        let l = Microflake {
                            alpha: D::var(alpha, 0),
                            optical_thickness: D::var(tau, 1),
                        };
                        let s = specular_lobe(wi, wo, m, t, l);
                        assert!(
                            s.is_finite() && s.v >= 0.0,
                            "g={g} a={alpha} tau={tau}: {s:?}"
                        );
                        let dn = V3::<D>::from_f64([1.0, 0.0, 1.0]).normalize_or(m);
                        let d = diffuse_cosine(wi, m, dn, D::var(0.5, 2));
                        assert!(d.is_finite() && d.v >= 0.0);
                    }
                }
            }
        }
        // Exactly opposite directions (both on the surface) and below-surface give zero.
        let z = v(0.0, 0.0, 1.0);
        assert_eq!(
            specular_lobe(
                v(1.0, 0.0, 0.0),
                v(-1.0, 0.0, 0.0),
                z,
                v(0.0, 1.0, 0.0),
                lobe(0.3, 1.0)
            ),
            0.0
        );
        assert_eq!(
            specular_lobe(v(0.0, 0.3, -0.1), z, z, v(0.0, 1.0, 0.0), lobe(0.3, 1.0)),
            0.0
        );
        assert_eq!(diffuse_cosine(v(0.0, 0.3, -0.1), z, z, 0.5), 0.0);
    }

    #[test]
    fn zero_optical_thickness_gives_no_specular() {
        let z = v(0.0, 0.0, 1.0);
        assert_eq!(
            specular_lobe(z, z, z, v(0.0, 1.0, 0.0), lobe(0.3, 0.0)),
            0.0
        );
    }

    #[test]
    fn evaluate_brdf_divides_diffuse_by_cosine() {
        let r = evaluate_brdf(
            [0.0, 0.6, 0.8],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [1.0, 0.0, 0.0],
            0.3,
            2.0,
            0.0,
        );
        // w = 0: plain Lambertian, f = k_d/π.
        assert!((r.diffuse[0] - 0.5 / PI).abs() < 1e-14);
        assert_eq!(r.specular[1], 0.0);
        assert!(r.specular[0] > 0.0);
        assert!((r.total()[0] - r.specular[0] - r.diffuse[0]).abs() < 1e-15);
    }

    #[test]
    fn near_horizon_and_zero_thickness_give_zero_not_overflow() {
        // c_i·c_o = 1e-340 underflows: the earlier code took the NaN depth as opaque and
        // returned 1.3e169 for Tρ = 0.
        for tau in [0.0, 1e-9, 2.0] {
            let v = evaluate_brdf(
                [1.0, 0.0, 1e-170],
                [-1.0, 0.0, 1e-170],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 0.0],
                [0.5; 3],
                [0.5; 3],
                0.3,
                tau,
                0.5,
            );
            assert_eq!(v.specular, [0.0; 3], "tau {tau}");
            assert!(v.total().iter().all(|x| x.is_finite()));
        }
        // Tρ = 0 is zero everywhere above the horizon, with a finite ∂/∂Tρ.
        let tau = Dual64::<1>::var(0.0, 0);
        let wi = V3::from_f64([1.0, 0.0, 1e-6]).normalize_or(V3::from_f64([0.0, 0.0, 1.0]));
        let wo = V3::from_f64([-1.0, 0.2, 1e-6]).normalize_or(V3::from_f64([0.0, 0.0, 1.0]));
        let s = specular_lobe(
            wi,
            wo,
            V3::from_f64([0.0, 0.0, 1.0]),
            V3::from_f64([1.0, 0.0, 0.0]),
            Microflake {
                alpha: Dual64::cst(0.3),
                optical_thickness: tau,
            },
        );
        assert_eq!(s.v, 0.0);
        assert!(s.d[0].is_finite() && s.d[0] > 0.0);
    }

    #[test]
    fn no_finite_directions_give_non_finite_or_overflowing_values() {
        // A deterministic sweep over directions of every scale, grazing ones included.
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut next = || {
            state = crate::noise::splitmix64(state);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            let scale = 10f64.powi((state % 600) as i32 - 300);
            (u * 2.0 - 1.0) * scale
        };
        let mut tried = 0;
        for _ in 0..20_000 {
            let v: Vec<[f64; 3]> = (0..5).map(|_| [next(), next(), next()]).collect();
            for tau in [0.0, 1e-9, 2.0, 1e3] {
                let f = evaluate_brdf(
                    v[0], v[1], v[2], v[3], v[4], [0.7; 3], [0.9; 3], 1e-3, tau, 1.0,
                );
                // Bound from the equations at c ≥ MIN_COSINE: D ≤ 1/(πα), σ ≥ α, so
                // f_r ≤ 1/(8πα²·MIN_COSINE) + 1/(π·MIN_COSINE) ≈ 4e13 for α = 1e-3.
                let bound = 1.0 / (8.0 * PI * 1e-6 * MIN_COSINE) + 1.0 / (PI * MIN_COSINE);
                for x in f.total() {
                    assert!(
                        x.is_finite() && (0.0..=bound).contains(&x),
                        "{v:?} tau {tau}: {f:?}"
                    );
                }
                tried += 1;
            }
        }
        assert_eq!(tried, 80_000);
    }

    #[test]
    fn tiny_and_huge_vectors_normalise_exactly() {
        let eval = |t: [f64; 3]| {
            evaluate_brdf(
                [0.3, 0.1, 1.0],
                [-0.2, 0.3, 1.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, 1.0],
                t,
                [0.5; 3],
                [0.5; 3],
                0.3,
                2.0,
                0.5,
            )
        };
        let reference = eval([1.0, 0.0, 0.0]);
        for scale in [1e-300, 1e-13, 1e-11, 1e300] {
            assert_eq!(eval([scale, 0.0, 0.0]), reference, "scale {scale}");
        }
        assert_eq!(unit_direction([0.0; 3]), None);
        assert_eq!(unit_direction([f64::NAN, 1.0, 0.0]), None);
        assert_eq!(unit_direction([f64::INFINITY, 1.0, 0.0]), None);
        let u = unit_direction([3e-320, 4e-320, 0.0]).unwrap();
        assert!((u[0] - 0.6).abs() < 1e-3 && (u[1] - 0.8).abs() < 1e-3);
    }
}
