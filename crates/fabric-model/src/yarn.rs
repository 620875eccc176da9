//! Yarn geometry: which float is on top at a fabric point and its shading frame
//! (docs/model.md).
//!
//! Fabric coordinates (s, t) are in millimetres; warps run along t, wefts along s. A float is
//! a bent half-round yarn (Irawan and Marschner): tilt θ = (2b/L)·u_max along the yarn,
//! azimuth φ = π·a/w across it.

use crate::noise::SegmentNoise;
use crate::pattern::{CellInfo, WeavePattern, YarnKind};
use crate::real::{Real, V3};

/// Millimetres per inch: pitch = 25.4 / density.
pub const MM_PER_INCH: f64 = 25.4;

/// The yarn normal and tangent in the fabric's local frame (s, t, macro normal).
#[derive(Clone, Copy, Debug)]
pub struct YarnFrame<R> {
    pub normal: V3<R>,
    pub tangent: V3<R>,
}

/// Position of a fabric point in cell units, split into the integer cell and the fraction.
/// The fraction's value comes from f64 (exact to the last bit of the cell), its derivative
/// with respect to the density is s/25.4 (from x = s·y/25.4).
#[inline]
fn cell_coordinate<R: Real>(pos_mm: f64, density: R) -> (i64, R) {
    let x = pos_mm * density.value() / MM_PER_INCH;
    let cell = crate::real::floor_i64(x);
    let frac =
        R::cst(x - cell as f64) + (density - R::cst(density.value())).scale(pos_mm / MM_PER_INCH);
    (cell, frac)
}

/// The float on top at (s, t), and the point's position along and across it.
#[derive(Clone, Copy, Debug)]
pub struct YarnPoint<R> {
    pub cell: CellInfo,
    /// Across the yarn, in yarn widths, in [−1/2, 1/2).
    pub across: R,
    /// Along the float, in float lengths, in [−1/2, 1/2).
    pub along: R,
}

/// Locate the top yarn at (s, t) mm for the given warp and weft densities (yarns/inch), the
/// yarns filling their cells (the paper's model).
pub fn locate<R: Real>(
    pattern: &WeavePattern,
    s_mm: f64,
    t_mm: f64,
    warp_density: R,
    weft_density: R,
) -> YarnPoint<R> {
    let (j, fs) = cell_coordinate(s_mm, warp_density);
    let (k, ft) = cell_coordinate(t_mm, weft_density);
    point_on(pattern.cell(j, k), j, k, fs, ft, R::one())
}

/// The yarn seen at (s, t) mm where yarns may be narrower than their cells (widths
/// `[warp, weft]`, fractions of the cell): the top yarn where it covers the point; else the
/// yarn under the crossing, where it does (it shows beside the top yarn, shaded as a float
/// of one cell bending under it); else `None`, a gap between yarns. Which yarn covers a
/// point depends on the widths' values only: the derivative with respect to a width is that
/// of the seen yarn's shading across it, not of its edges (docs/model.md).
pub fn locate_visible<R: Real>(
    pattern: &WeavePattern,
    s_mm: f64,
    t_mm: f64,
    warp_density: R,
    weft_density: R,
    widths: [R; 2],
) -> Option<YarnPoint<R>> {
    let (j, fs) = cell_coordinate(s_mm, warp_density);
    let (k, ft) = cell_coordinate(t_mm, weft_density);
    let covers = |frac: R, width: R| (frac.value() - 0.5).abs() <= 0.5 * width.value();
    let on = [
        covers(fs, widths[YarnKind::Warp.index()]),
        covers(ft, widths[YarnKind::Weft.index()]),
    ];
    let top = pattern.cell(j, k);
    let seen = if on[top.top.index()] {
        top
    } else {
        let under = top.top.other();
        if !on[under.index()] {
            return None;
        }
        // The under yarn at this crossing: yarn j (a warp) or k (a weft), one cell long.
        let (yarn, at) = match under {
            YarnKind::Warp => (j, k),
            YarnKind::Weft => (k, j),
        };
        CellInfo {
            top: under,
            yarn,
            float_start: at,
            float_len: 1,
        }
    };
    Some(point_on(seen, j, k, fs, ft, widths[seen.top.index()]))
}

/// Position on yarn `cell.top` of the point at fraction (fs, ft) of cell (j, k), across in
/// widths of a yarn `width` cells wide.
#[inline]
fn point_on<R: Real>(cell: CellInfo, j: i64, k: i64, fs: R, ft: R, width: R) -> YarnPoint<R> {
    let half = R::cst(0.5);
    let inv_len = 1.0 / cell.float_len as f64;
    match cell.top {
        // Warp j runs along t: across = s offset from the warp's centre line.
        YarnKind::Warp => YarnPoint {
            cell,
            across: (fs - half) / width,
            along: (ft + R::cst((k - cell.float_start) as f64)).scale(inv_len) - half,
        },
        // Weft k runs along s; its local +x is the fabric's −t.
        YarnKind::Weft => YarnPoint {
            cell,
            across: (half - ft) / width,
            along: (fs + R::cst((j - cell.float_start) as f64)).scale(inv_len) - half,
        },
    }
}

/// The unscaled bent-yarn frame at a point: with θ = 2·along·u_max and φ = π·across,
/// n = (sin φ, sin θ cos φ, cos θ cos φ), t = (0, cos θ, −sin θ) along the yarn's local +y,
/// turned by 90° about the macro normal for wefts.
pub fn bent_yarn_frame<R: Real>(p: &YarnPoint<R>, max_inclination_deg: R) -> YarnFrame<R> {
    let theta = (p.along * max_inclination_deg).scale(2.0 * std::f64::consts::PI / 180.0);
    let phi = p.across.scale(std::f64::consts::PI);
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    let n = V3::new(sp, st * cp, ct * cp);
    let t = V3::new(R::zero(), ct, -st);
    match p.cell.top {
        YarnKind::Warp => YarnFrame {
            normal: n,
            tangent: t,
        },
        // Local (x, y, z) → fabric (y, −x, z): local +y (along the yarn) becomes +s.
        YarnKind::Weft => YarnFrame {
            normal: V3::new(n.y, -n.x, n.z),
            tangent: V3::new(t.y, -t.x, t.z),
        },
    }
}

/// Heightfield scaling with normal noise (Eqs. 6–8): k = β·U_n, n' ∝ (k n_x, k n_y, n_z),
/// t' ∝ (t_x, t_y, k t_z). The division-free tangent stays perpendicular (n'·t' = k n·t = 0)
/// where Eq. 8's ratio is 0/0, and k ≤ 0 is allowed (it flips or flattens the slope).
pub fn scale_heightfield<R: Real>(f: &YarnFrame<R>, k: R) -> YarnFrame<R> {
    let up = V3::new(R::zero(), R::zero(), R::one());
    let n = V3::new(k * f.normal.x, k * f.normal.y, f.normal.z).normalize_or(up);
    let t = V3::new(f.tangent.x, f.tangent.y, k * f.tangent.z).normalize_or(f.tangent);
    YarnFrame {
        normal: n,
        tangent: t,
    }
}

/// Frame of the top yarn at (s, t), with heightfield scaling β and the segment's noise.
pub fn shading_frame<R: Real>(
    p: &YarnPoint<R>,
    beta: R,
    max_inclination_deg: R,
    noise: &SegmentNoise,
    q: u32,
) -> YarnFrame<R> {
    let f = bent_yarn_frame(p, max_inclination_deg);
    scale_heightfield(&f, noise.heightfield_factor(beta, q))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pattern::BuiltinPattern;
    use crate::real::Dual64;

    #[test]
    fn plain_weave_cells_and_offsets() {
        let p = WeavePattern::builtin(BuiltinPattern::Plain);
        // 25.4 yarns/inch = 1 mm pitch.
        let y = locate::<f64>(&p, 0.25, 0.5, 25.4, 25.4);
        assert_eq!(y.cell.top, YarnKind::Warp);
        assert!((y.across - (-0.25)).abs() < 1e-12);
        assert!(y.along.abs() < 1e-12);
        let y = locate::<f64>(&p, 1.5, 0.75, 25.4, 25.4);
        assert_eq!(y.cell.top, YarnKind::Weft);
        assert!((y.across - (-0.25)).abs() < 1e-12);
        assert!(y.along.abs() < 1e-12);
        // Negative coordinates fall in cell −1.
        let y = locate::<f64>(&p, -0.5, -0.5, 25.4, 25.4);
        assert_eq!(y.cell.top, YarnKind::Warp);
    }

    #[test]
    fn twill_float_position() {
        let p = WeavePattern::builtin(BuiltinPattern::Twill);
        // Warp 1 floats over rows 2, 3, 4; at t = 4.5 mm (pitch 1 mm) we are at 2.5/3 of it.
        let y = locate::<f64>(&p, 1.5, 4.5, 25.4, 25.4);
        assert_eq!(y.cell.top, YarnKind::Warp);
        assert_eq!(y.cell.float_len, 3);
        assert!((y.along - (2.5 / 3.0 - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn frame_is_orthonormal_and_crest_points_up() {
        let p = WeavePattern::builtin(BuiltinPattern::Satin);
        for i in 0..400 {
            let s = i as f64 * 0.0137 - 2.0;
            let t = i as f64 * 0.0291 - 3.0;
            let y = locate::<f64>(&p, s, t, 80.0, 60.0);
            let f = bent_yarn_frame(&y, 40.0);
            assert!((f.normal.length_squared() - 1.0).abs() < 1e-12);
            assert!((f.tangent.length_squared() - 1.0).abs() < 1e-12);
            assert!(f.normal.dot(f.tangent).abs() < 1e-12);
            for k in [-1.0, 0.0, 0.3, 1.0, 5.0] {
                let g = scale_heightfield(&f, k);
                assert!(g.normal.dot(g.tangent).abs() < 1e-12, "k={k}");
                assert!((g.normal.length_squared() - 1.0).abs() < 1e-12);
            }
        }
        // Centre of a float: normal = macro normal; tangent along the yarn.
        let y = YarnPoint::<f64> {
            cell: p.cell(0, 1),
            across: 0.0,
            along: 0.0,
        };
        let f = bent_yarn_frame(&y, 30.0);
        assert!((f.normal.z - 1.0).abs() < 1e-15);
        assert!(f.tangent.z.abs() < 1e-15);
    }

    #[test]
    fn inclination_and_azimuth_follow_the_formulas() {
        let p = WeavePattern::builtin(BuiltinPattern::Plain);
        let cell = p.cell(0, 0);
        assert_eq!(cell.top, YarnKind::Warp);
        let y = YarnPoint::<f64> {
            cell,
            across: 0.25,
            along: 0.5,
        };
        let f = bent_yarn_frame(&y, 30.0);
        let (th, ph) = (30f64.to_radians(), std::f64::consts::FRAC_PI_4);
        assert!((f.normal.x - ph.sin()).abs() < 1e-15);
        assert!((f.normal.y - th.sin() * ph.cos()).abs() < 1e-15);
        assert!((f.tangent.z + th.sin()).abs() < 1e-15);
        // A weft is the same yarn turned 90°: its tangent lies along +s.
        let wc = p.cell(1, 0);
        let yw = YarnPoint::<f64> {
            cell: wc,
            across: 0.0,
            along: 0.0,
        };
        let fw = bent_yarn_frame(&yw, 30.0);
        assert!((fw.tangent.x - 1.0).abs() < 1e-15);
    }

    #[test]
    fn zero_heightfield_flattens_and_edges_stay_finite() {
        type D = Dual64<2>;
        let p = WeavePattern::builtin(BuiltinPattern::Plain);
        let y = YarnPoint::<D> {
            cell: p.cell(0, 0),
            across: D::cst(-0.5), // the yarn's edge: n_z = 0
            along: D::cst(0.3),
        };
        for k in [0.0, -0.4, 1e-9, 3.0] {
            let f = scale_heightfield(&bent_yarn_frame(&y, D::var(30.0, 1)), D::var(k, 0));
            assert!(f.normal.x.is_finite() && f.normal.z.is_finite() && f.tangent.z.is_finite());
        }
        let f = scale_heightfield(&bent_yarn_frame(&y, D::cst(30.0)), D::cst(0.0));
        // n = (0, 0, 0) here: falls back to the macro normal.
        assert!((f.normal.z.v - 1.0).abs() < 1e-12);
    }

    #[test]
    fn density_derivative_of_the_offset() {
        let p = WeavePattern::builtin(BuiltinPattern::Plain);
        type D = Dual64<2>;
        let y = locate::<D>(&p, 3.3, 1.7, D::var(50.0, 0), D::var(40.0, 1));
        let h = 1e-6;
        let a = locate::<f64>(&p, 3.3, 1.7, 50.0 + h, 40.0);
        let b = locate::<f64>(&p, 3.3, 1.7, 50.0 - h, 40.0);
        assert!((y.across.d[0] - (a.across - b.across) / (2.0 * h)).abs() < 1e-6);
        let a = locate::<f64>(&p, 3.3, 1.7, 50.0, 40.0 + h);
        let b = locate::<f64>(&p, 3.3, 1.7, 50.0, 40.0 - h);
        assert!((y.along.d[1] - (a.along - b.along) / (2.0 * h)).abs() < 1e-6);
    }

    #[test]
    fn full_width_yarns_are_the_papers_model() {
        for pattern in [
            BuiltinPattern::Plain,
            BuiltinPattern::Satin,
            BuiltinPattern::Twill90,
        ] {
            let p = WeavePattern::builtin(pattern);
            for i in 0..500 {
                let (s, t) = (i as f64 * 0.0173 - 3.0, i as f64 * 0.0311 - 4.0);
                let a = locate::<f64>(&p, s, t, 70.0, 55.0);
                let b = locate_visible::<f64>(&p, s, t, 70.0, 55.0, [1.0, 1.0]).unwrap();
                assert_eq!(a.cell, b.cell);
                assert_eq!((a.across, a.along), (b.across, b.along));
            }
        }
    }

    #[test]
    fn narrow_yarns_show_the_under_yarn_and_gaps() {
        let p = WeavePattern::builtin(BuiltinPattern::Plain);
        // 25.4 yarns/inch = 1 mm cells; cell (0, 0) has the warp on top.
        let seen = |s: f64, t: f64| locate_visible::<f64>(&p, s, t, 25.4, 25.4, [0.6, 0.8]);
        // On the warp's band: the warp, across rescaled to its width.
        let y = seen(0.35, 0.5).unwrap();
        assert_eq!(y.cell.top, YarnKind::Warp);
        assert!((y.across - (-0.25)).abs() < 1e-12);
        // Beside the warp, on the weft's band: the weft under the crossing, one cell long.
        let y = seen(0.1, 0.5).unwrap();
        assert_eq!(
            (y.cell.top, y.cell.yarn, y.cell.float_len),
            (YarnKind::Weft, 0, 1)
        );
        assert!(y.across.abs() < 1e-12 && (y.along - (0.1 - 0.5)).abs() < 1e-12);
        // Off both bands: a gap.
        assert!(seen(0.1, 0.05).is_none());
        // The under yarn's segment is its own: no float of that yarn has its key.
        let under = seen(0.1, 0.5).unwrap().cell;
        let floats: Vec<u64> = (0..8)
            .map(|j| p.cell(j, 0))
            .filter(|c| c.top == YarnKind::Weft)
            .map(|c| c.segment_key())
            .collect();
        assert!(!floats.contains(&under.segment_key()));
    }

    #[test]
    fn width_derivative_of_the_offset() {
        type D = Dual64<2>;
        let p = WeavePattern::builtin(BuiltinPattern::Twill);
        let h = 1e-7;
        for (s, t) in [(0.37, 1.2), (2.05, 0.41), (1.33, 3.71)] {
            let widths = |a: f64, b: f64| [D::var(a, 0), D::var(b, 1)];
            let Some(y) =
                locate_visible::<D>(&p, s, t, D::cst(40.0), D::cst(30.0), widths(0.7, 0.9))
            else {
                continue;
            };
            let k = y.cell.top.index();
            let at = |dw: f64| {
                let mut w = [0.7, 0.9];
                w[k] += dw;
                locate_visible::<f64>(&p, s, t, 40.0, 30.0, w)
                    .unwrap()
                    .across
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!(
                (y.across.d[k] - fd).abs() < 1e-6,
                "{} vs {fd}",
                y.across.d[k]
            );
            assert_eq!(y.across.d[1 - k], 0.0);
        }
    }
}
