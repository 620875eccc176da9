//! The weave family (plain, twill, satin) read from the photo's power spectrum at its yarn
//! lattice, with no model (docs/fit.md, "The weave family of a flat photo").
//!
//! With the yarn pitches found ([`crate::yarn_lattice`]: f_x, f_y in frequency bins), a
//! draft d of repeat R puts its peaks at (u·f_x/R, v·f_y/R) with strength |D(u, v)|², D the
//! draft's 2-D DFT (the yarns' own profile multiplies all of them alike near the centre).
//! Off the axes and inside the first yarn zone (|k_x| < f_x, |k_y| < f_y) these peaks are
//! the draft's alone: a plain weave's four at (±f_x/2, ±f_y/2), a twill's along a diagonal, a
//! satin's scattered by its step. Each candidate draft's predicted peaks, as Gaussian blobs
//! of one bin, are correlated with the photo's whitened log spectrum (log power less its
//! median at each radius, negative values cut to zero) over the same zone bins; the best
//! correlation per family names the family. Candidates: the plain weave, twills of repeat
//! 3, 4, 6 and 8 (every float length, both diagonals) and satins of 5, 7 and 8. Not a
//! draft reading (that needs the model, `draft.rs`): the family and a repeat, where the
//! loss of a model that does not look like the photo cannot tell them.

use crate::yarn_lattice::YarnLattice;
use fabric_model::BuiltinPattern;
use serde::Serialize;

/// A weave family; a 90° turn is the same family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WeaveFamily {
    Plain,
    Twill,
    Satin,
}

impl WeaveFamily {
    pub const ALL: [WeaveFamily; 3] = [WeaveFamily::Plain, WeaveFamily::Twill, WeaveFamily::Satin];

    pub fn of(p: BuiltinPattern) -> Self {
        match p {
            BuiltinPattern::Plain => WeaveFamily::Plain,
            BuiltinPattern::Twill | BuiltinPattern::Twill90 => WeaveFamily::Twill,
            BuiltinPattern::Satin | BuiltinPattern::Satin90 => WeaveFamily::Satin,
        }
    }

    /// The built-in patterns of this family.
    pub fn builtins(self) -> impl Iterator<Item = BuiltinPattern> {
        BuiltinPattern::ALL
            .into_iter()
            .filter(move |&b| WeaveFamily::of(b) == self)
    }

    pub fn name(self) -> &'static str {
        match self {
            WeaveFamily::Plain => "plain",
            WeaveFamily::Twill => "twill",
            WeaveFamily::Satin => "satin",
        }
    }
}

/// A family is read where its best correlation reaches this and leads the next family's by
/// [`MIN_MARGIN`]. On the labelled development photos of docs/results.md the right family
/// scored 0.5–0.93 and led by 0.1–0.5 on most.
pub const MIN_CORRELATION: f64 = 0.3;
pub const MIN_MARGIN: f64 = 0.08;

/// What the spectrum says about the weave.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WeaveReading {
    /// The family of the best-correlated draft, where it is read ([`Self::is_read`]).
    pub family: WeaveFamily,
    /// The best draft's repeat (yarns).
    pub repeat: usize,
    /// The best draft in the model's frame (rows = wefts, the first at the bottom of the
    /// image as the fabric's t runs up it; 1 = warp on top). Which yarn is on top is not in
    /// the spectrum: its complement is as likely.
    pub draft: Vec<Vec<u8>>,
    /// Each family's best correlation, plain, twill, satin.
    pub correlation: [f64; 3],
}

impl WeaveReading {
    /// Whether the best family stands out: correlation and lead over the next.
    pub fn is_read(&self) -> bool {
        let i = WeaveFamily::ALL
            .iter()
            .position(|f| *f == self.family)
            .unwrap_or(0);
        let best = self.correlation[i];
        let next = (0..3)
            .filter(|&j| j != i)
            .map(|j| self.correlation[j])
            .fold(f64::NEG_INFINITY, f64::max);
        best >= MIN_CORRELATION && best - next >= MIN_MARGIN
    }
}

/// A candidate draft: its family, repeat and rows (1 = warp on top).
struct Candidate {
    family: WeaveFamily,
    draft: Vec<Vec<u8>>,
}

fn candidates() -> Vec<Candidate> {
    let mut out = vec![Candidate {
        family: WeaveFamily::Plain,
        draft: vec![vec![1, 0], vec![0, 1]],
    }];
    for r in [3usize, 4, 6, 8] {
        for up in 1..r {
            for mirror in [false, true] {
                let draft = (0..r)
                    .map(|y| {
                        (0..r)
                            .map(|x| {
                                let x = if mirror { r - 1 - x } else { x };
                                u8::from((x + r * r - y) % r < up)
                            })
                            .collect()
                    })
                    .collect();
                out.push(Candidate {
                    family: WeaveFamily::Twill,
                    draft,
                });
            }
        }
    }
    for (r, steps) in [(5usize, &[2usize, 3][..]), (7, &[2, 3, 4, 5]), (8, &[3, 5])] {
        for &step in steps {
            let draft = (0..r)
                .map(|y| {
                    (0..r)
                        .map(|x| u8::from((x + r * r - step * y) % r == 0))
                        .collect()
                })
                .collect();
            out.push(Candidate {
                family: WeaveFamily::Satin,
                draft,
            });
        }
    }
    out
}

/// |D(u, v)|² of a draft over its repeat, normalised by the DC term: `[v][u]`.
fn draft_power(draft: &[Vec<u8>]) -> Vec<Vec<f64>> {
    let r = draft.len();
    let total: f64 = draft.iter().flatten().map(|&b| b as f64).sum();
    let tau = std::f64::consts::TAU;
    (0..r)
        .map(|v| {
            (0..r)
                .map(|u| {
                    let (mut re, mut im) = (0.0, 0.0);
                    for (y, row) in draft.iter().enumerate() {
                        for (x, &b) in row.iter().enumerate() {
                            let a = -tau * (u * x + v * y) as f64 / r as f64;
                            re += b as f64 * a.cos();
                            im += b as f64 * a.sin();
                        }
                    }
                    (re * re + im * im) / (total * total).max(1e-12)
                })
                .collect()
        })
        .collect()
}

/// The log power less its median at each integer radius, cut below at zero: the peaks that
/// stand out of the spectrum's 1/f fall. `power` is n×n, unshifted.
fn whitened(power: &[f64], n: usize) -> Vec<f64> {
    let signed = |k: usize| {
        if k >= n / 2 {
            k as f64 - n as f64
        } else {
            k as f64
        }
    };
    let radius = |i: usize| signed(i % n).hypot(signed(i / n)).round() as usize;
    let rmax = radius(n / 2 * n + n / 2) + 1;
    let mut rings: Vec<Vec<f64>> = vec![Vec::new(); rmax + 1];
    let log: Vec<f64> = power.iter().map(|p| (p + 1e-300).ln()).collect();
    for (i, &l) in log.iter().enumerate() {
        rings[radius(i)].push(l);
    }
    let medians: Vec<f64> = rings
        .iter_mut()
        .map(|r| {
            if r.is_empty() {
                return 0.0;
            }
            r.sort_by(f64::total_cmp);
            r[r.len() / 2]
        })
        .collect();
    log.iter()
        .enumerate()
        .map(|(i, &l)| (l - medians[radius(i)]).max(0.0))
        .collect()
}

/// The weave family of a photo whose mean Welch power spectrum (n×n, unshifted) is `power`
/// and whose yarn lattice is `lattice`; `None` where the first yarn zone is too small to
/// hold a draft's peaks (pitches under 4 bins).
pub fn read_weave_family(power: &[f64], n: usize, lattice: &YarnLattice) -> Option<WeaveReading> {
    let f = lattice.period_px.map(|p| n as f64 / p);
    if f.iter().any(|&v| !(v.is_finite() && v >= 4.0)) {
        return None;
    }
    let white = whitened(power, n);
    // The zone's bins, off the axes (yarn profile, shading) and off its edges (the yarns').
    let half = f.map(|v| (v - 1.5).floor() as i64);
    let (wx, wy) = ((2 * half[0] + 1) as usize, (2 * half[1] + 1) as usize);
    let inside = |kx: i64, ky: i64| {
        kx.abs() > 1 && ky.abs() > 1 && kx.abs() <= half[0] && ky.abs() <= half[1]
    };
    let bin = |k: i64| k.rem_euclid(n as i64) as usize;
    let mut zone: Vec<(usize, f64)> = Vec::new();
    for ky in -half[1]..=half[1] {
        for kx in -half[0]..=half[0] {
            if inside(kx, ky) {
                let local = (ky + half[1]) as usize * wx + (kx + half[0]) as usize;
                zone.push((local, white[bin(ky) * n + bin(kx)]));
            }
        }
    }
    if zone.len() < 16 {
        return None;
    }
    let mut best: [(f64, usize); 3] = [(f64::NEG_INFINITY, 0); 3];
    let mut best_draft: [Vec<Vec<u8>>; 3] = Default::default();
    for c in candidates() {
        let r = c.draft.len();
        let d = draft_power(&c.draft);
        let mut predicted = vec![0.0; wx * wy];
        for v in -(r as i64) + 1..r as i64 {
            for u in -(r as i64) + 1..r as i64 {
                let w = d[v.rem_euclid(r as i64) as usize][u.rem_euclid(r as i64) as usize];
                if u % r as i64 == 0 || v % r as i64 == 0 || w < 1e-9 {
                    continue;
                }
                let centre = [u as f64 * f[0] / r as f64, v as f64 * f[1] / r as f64];
                add_blob(&mut predicted, [wx, wy], half, centre, w);
            }
        }
        let corr = correlation(zone.iter().map(|&(i, o)| (predicted[i], o)));
        let k = WeaveFamily::ALL
            .iter()
            .position(|x| *x == c.family)
            .unwrap();
        if corr > best[k].0 {
            best[k] = (corr, r);
            best_draft[k] = c.draft.clone();
        }
    }
    let (k, &(_, repeat)) = best
        .iter()
        .enumerate()
        .max_by(|a, b| a.1 .0.total_cmp(&b.1 .0))?;
    Some(WeaveReading {
        family: WeaveFamily::ALL[k],
        repeat,
        // The candidates' rows run down the image; the fabric's t runs up it.
        draft: best_draft[k].iter().rev().cloned().collect(),
        correlation: best.map(|b| if b.0.is_finite() { b.0 } else { 0.0 }),
    })
}

/// A Gaussian of one bin's σ and height `w` at `centre` (bins from the zone's middle),
/// added into the zone's raster (`size`, with `half` bins either side of the middle).
fn add_blob(raster: &mut [f64], size: [usize; 2], half: [i64; 2], centre: [f64; 2], w: f64) {
    const REACH: i64 = 3;
    let (cx, cy) = (centre[0].round() as i64, centre[1].round() as i64);
    for ky in cy - REACH..=cy + REACH {
        for kx in cx - REACH..=cx + REACH {
            if kx.abs() > half[0] || ky.abs() > half[1] {
                continue;
            }
            let d2 = (kx as f64 - centre[0]).powi(2) + (ky as f64 - centre[1]).powi(2);
            let i = (ky + half[1]) as usize * size[0] + (kx + half[0]) as usize;
            raster[i] += w * (-0.5 * d2).exp();
        }
    }
}

/// Pearson's correlation of (a, b) pairs; 0 where either is constant.
fn correlation(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    let v: Vec<(f64, f64)> = pairs.collect();
    let (saa, sab, sbb) = crate::metrics::centred_moments(&v);
    if saa <= 0.0 || sbb <= 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::yarn_lattice::tests::{flat_render, flat_render_draft};
    use crate::yarn_lattice::{welch_of, yarn_lattice};

    /// Renders of every built-in weave at two lattices: the family read is the weave's.
    #[test]
    fn the_family_of_every_builtin_weave_is_read() {
        for pattern in BuiltinPattern::ALL {
            for period in [[9.0, 13.0], [12.0, 7.0]] {
                let photo = flat_render(pattern, period);
                let lattice = yarn_lattice(&photo).unwrap();
                let (power, n) = welch_of(&photo).unwrap();
                let r = read_weave_family(&power, n, &lattice).unwrap();
                assert_eq!(
                    r.family,
                    WeaveFamily::of(pattern),
                    "{pattern:?} {period:?}: {r:?}"
                );
                assert!(r.is_read(), "{pattern:?} {period:?}: {r:?}");
            }
        }
    }

    /// A 3-end twill and a 7-end satin, beyond the built-ins: the draft read is the weave's
    /// (up to a shift, or its complement: which yarn is on top is not in the spectrum).
    #[test]
    fn drafts_beyond_the_builtins_are_read_in_the_models_frame() {
        use fabric_model::pattern::same_up_to_shift;
        let twill3 = vec![vec![1, 1, 0], vec![0, 1, 1], vec![1, 0, 1]];
        let satin7: Vec<Vec<u8>> = (0..7)
            .map(|y| {
                (0..7)
                    .map(|x| u8::from((x + 49 - 3 * y) % 7 == 0))
                    .collect()
            })
            .collect();
        for (truth, family) in [(twill3, WeaveFamily::Twill), (satin7, WeaveFamily::Satin)] {
            let photo = flat_render_draft(&truth, [8.0, 10.0]);
            let lattice = yarn_lattice(&photo).unwrap();
            let (power, n) = welch_of(&photo).unwrap();
            let r = read_weave_family(&power, n, &lattice).unwrap();
            let complement: Vec<Vec<u8>> = r
                .draft
                .iter()
                .map(|row| row.iter().map(|b| 1 - b).collect())
                .collect();
            assert_eq!(r.family, family, "{r:?}");
            assert!(
                same_up_to_shift(&r.draft, &truth) || same_up_to_shift(&complement, &truth),
                "{:?} against {truth:?}",
                r.draft
            );
        }
    }

    /// The draft spectra: a plain weave's energy sits at (1, 1) alone.
    #[test]
    fn a_plain_weaves_draft_power_is_its_checkerboard() {
        let d = draft_power(&[vec![1, 0], vec![0, 1]]);
        assert!((d[0][0] - 1.0).abs() < 1e-12 && (d[1][1] - 1.0).abs() < 1e-12);
        assert!(d[0][1] < 1e-12 && d[1][0] < 1e-12);
    }
}
