//! The weave repeat's period along each axis, from the photo's spectral peaks, with no model
//! and no pattern assumed (docs/fit.md, "The repeat's comb").
//!
//! A weave is periodic with its repeat: a draft W ends wide and H picks tall at yarn
//! frequencies (f_x, f_y) puts every spectral peak at (a·f_x/W, b·f_y/H) for integers a, b.
//! The x coordinates of all peaks are therefore multiples of one fundamental F = f_x/W (and
//! the y coordinates of G = f_y/H): a comb. The comb is found where the weights of the
//! peaks' phases k/F agree (Σ w cos 2πk/F, the largest F within [`COMB_AGREEMENT`] of the
//! best, since every divisor of F agrees as well), then refined by least squares on the
//! matched multiples. Which multiple of F is the yarn frequency (the repeat's size) the
//! spectrum alone does not say: on a draft that is not regular (herringbones, baskets,
//! random interlacings) the yarn frequency itself may carry no energy at all (docs/results.md);
//! the fit reads a draft at each multiple and the loss decides (`fit::draft_candidate`).
//!
//! The photo's own pixel grid folds harmonics above its Nyquist frequency back into the
//! spectrum (a 16-spp render or a camera integrates each pixel, which does not remove them):
//! a peak at n − k may stand for one at k, and the agreement counts whichever is nearer in
//! the upper half of the band.

use crate::spectrum::Marginals;
use fabric_model::yarn::MM_PER_INCH;
use rayon::prelude::*;
use serde::Serialize;

/// Peaks counted: the strongest this many local maxima of the whitened spectrum.
const PEAKS: usize = 60;
/// A peak counts where its power is this many times the median of its neighbourhood.
const MIN_PEAK_PROMINENCE: f64 = 30.0;
/// Half side of the neighbourhood a peak's prominence is measured against (bins).
const NEIGHBOURHOOD: usize = 7;
/// The comb is the largest fundamental whose agreement is this share of the best one's.
pub const COMB_AGREEMENT: f64 = 0.85;
/// Fewest peaks off an axis for a comb along it.
const MIN_PEAKS: usize = 4;

/// The repeat's fundamental frequency along the patch's s axis (between warps) and t axis
/// (between wefts), as repeats per inch: the yarn densities are multiples of these.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RepeatComb {
    /// Repeats per inch along s (warp) and t (weft).
    pub repeats_per_inch: [f64; 2],
    /// Each comb's agreement: the peaks' weighted mean cos 2πk/F (1: every peak on it).
    pub agreement: [f64; 2],
    /// Peaks the comb was read from.
    pub peaks: usize,
}

impl RepeatComb {
    /// The yarn densities (yarns/inch, warp and weft) of a repeat `ends` × `picks`.
    pub fn densities(&self, ends: usize, picks: usize) -> [f64; 2] {
        [
            self.repeats_per_inch[0] * ends as f64,
            self.repeats_per_inch[1] * picks as f64,
        ]
    }
}

/// A spectral peak: its prominence (ln of power over the neighbourhood's median) and its
/// frequency in bins, refined by parabolas (kx signed, ky ≥ 0: one half-plane).
#[derive(Clone, Copy, Debug)]
struct Peak {
    prominence: f64,
    k: [f64; 2],
}

/// The repeat's comb of a patch's spectrum ([`Marginals::power`], Hann-windowed, bin
/// (kx, ky) at `ky * n + kx`), or `None` where too few peaks stand out along an axis.
pub fn repeat_comb(m: &Marginals) -> Option<RepeatComb> {
    let peaks = spectral_peaks(&m.power, m.n);
    let per_bin = MM_PER_INCH / (m.n as f64 * m.spacing_mm);
    let mut out = RepeatComb {
        repeats_per_inch: [0.0; 2],
        agreement: [0.0; 2],
        peaks: peaks.len(),
    };
    for axis in 0..2 {
        let along: Vec<(f64, f64)> = peaks
            .iter()
            .map(|p| (p.prominence, p.k[axis].abs()))
            .filter(|&(_, k)| k > 1.0)
            .collect();
        if along.len() < MIN_PEAKS {
            return None;
        }
        let (f, agreement) = fundamental(&along, m.n)?;
        out.repeats_per_inch[axis] = f * per_bin;
        out.agreement[axis] = agreement;
    }
    Some(out)
}

/// The strongest [`PEAKS`] local maxima (3 × 3) of the power at least 3 bins from the
/// origin, in one half-plane, whose prominence exceeds [`MIN_PEAK_PROMINENCE`].
fn spectral_peaks(power: &[f64], n: usize) -> Vec<Peak> {
    // Each bin's log once: the maximum test alone reads every bin nine times.
    let log_power: Vec<f64> = power.iter().map(|p| (p + 1e-300).ln()).collect();
    let ln = |kx: i64, ky: i64| -> f64 {
        let (x, y) = (
            kx.rem_euclid(n as i64) as usize,
            ky.rem_euclid(n as i64) as usize,
        );
        log_power[y * n + x]
    };
    let h = (n / 2) as i64;
    // A bin is a peak by its own neighbourhood alone: the rows are searched in parallel
    // (and collected in order, as one at a time).
    let peak_at = |kx: i64, ky: i64| -> Option<Peak> {
        if (ky == 0 && kx <= 0) || kx * kx + ky * ky < 9 {
            return None;
        }
        let c = ln(kx, ky);
        let is_max = (-1..=1)
            .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
            .filter(|&d| d != (0, 0))
            .all(|(dx, dy)| c > ln(kx + dx, ky + dy));
        if !is_max {
            return None;
        }
        let r = NEIGHBOURHOOD as i64;
        let mut around: Vec<f64> = (-r..=r)
            .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
            .map(|(dx, dy)| ln(kx + dx, ky + dy))
            .collect();
        let mid = around.len() / 2;
        let median = *around.select_nth_unstable_by(mid, f64::total_cmp).1;
        let prominence = c - median;
        (prominence > MIN_PEAK_PROMINENCE.ln()).then(|| {
            let offset = |a: f64, b: f64| parabola(a, c, b);
            Peak {
                prominence,
                k: [
                    kx as f64 + offset(ln(kx - 1, ky), ln(kx + 1, ky)),
                    ky as f64 + offset(ln(kx, ky - 1), ln(kx, ky + 1)),
                ],
            }
        })
    };
    let mut found: Vec<Peak> = (0..h)
        .into_par_iter()
        .flat_map_iter(|ky| ((-h + 1)..h).filter_map(move |kx| peak_at(kx, ky)))
        .collect();
    found.sort_by(|a, b| b.prominence.total_cmp(&a.prominence));
    found.truncate(PEAKS);
    found
}

/// The vertex of the parabola through (−1, a), (0, b), (1, c), within half a bin.
fn parabola(a: f64, b: f64, c: f64) -> f64 {
    let d = a - 2.0 * b + c;
    if d < 0.0 {
        (0.5 * (a - c) / d).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// The comb's fundamental (bins) of peaks (prominence, |k|) and its agreement: the largest
/// frequency between 1.5 bins and n/2.5 whose agreement is [`COMB_AGREEMENT`] of the best,
/// refined by least squares on the peaks within 0.15 of a multiple.
fn fundamental(peaks: &[(f64, f64)], n: usize) -> Option<(f64, f64)> {
    let floor = MIN_PEAK_PROMINENCE.ln();
    let w: Vec<f64> = peaks.iter().map(|p| p.0 - floor + 1.0).collect();
    let total: f64 = w.iter().sum();
    let nf = n as f64;
    let agreement = |f: f64| -> f64 {
        peaks
            .iter()
            .zip(&w)
            .map(|(&(_, k), &wi)| wi * (std::f64::consts::TAU * phase_error(k, f, nf)).cos())
            .sum::<f64>()
            / total
    };
    let (lo, hi, steps) = (1.5f64, nf / 2.5, 6000);
    // The grid's points side by side (each a cosine per peak), collected in order.
    let grid: Vec<(f64, f64)> = (0..steps)
        .into_par_iter()
        .map(|i| {
            let f = (lo.ln() + (hi / lo).ln() * i as f64 / (steps - 1) as f64).exp();
            (f, agreement(f))
        })
        .collect();
    let best = grid.iter().map(|g| g.1).fold(f64::MIN, f64::max);
    if best <= 0.0 {
        return None;
    }
    let mut f = grid.iter().rev().find(|g| g.1 >= COMB_AGREEMENT * best)?.0;
    // Least squares through the origin on the directly matched multiples (an alias's
    // position depends on the pixel grid, not on the weave).
    for tolerance in [0.15, 0.08, 0.04, 0.02] {
        let (mut num, mut den) = (0.0, 0.0);
        for (&(_, k), &wi) in peaks.iter().zip(&w) {
            let a = (k / f).round();
            if a >= 1.0 && (k / f - a).abs() < tolerance {
                num += wi * a * k;
                den += wi * a * a;
            }
        }
        if den <= 0.0 {
            return None;
        }
        f = num / den;
    }
    Some((f, agreement(f)))
}

/// How far `k` lies from the nearest multiple of `f` (in units of f), or, in the upper half
/// of the band, its alias n − k where that is nearer.
fn phase_error(k: f64, f: f64, n: f64) -> f64 {
    let direct = k / f - (k / f).round();
    if k > n / 4.0 {
        let alias = (n - k) / f - ((n - k) / f).round();
        if alias.abs() < direct.abs() {
            return alias;
        }
    }
    direct
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::yarn_lattice::tests::flat_render_draft;

    /// Marginals of a flat photo's centre patch at one pixel per sample.
    fn marginals(photo: &crate::Photo, mm_per_px: f64) -> Marginals {
        let n = 256;
        let off = (photo.side as usize - n) / 2;
        let lum: Vec<f64> = (0..n * n)
            .map(|i| {
                crate::photo::luminance(photo.at((off + i % n) as u32, (off + i / n) as u32)) as f64
            })
            .collect();
        let hann = crate::fft::hann(n);
        let mean = lum.iter().sum::<f64>() / lum.len() as f64;
        let img: Vec<f64> = (0..n * n)
            .map(|k| (lum[k] - mean) * hann[k % n] * hann[k / n])
            .collect();
        Marginals {
            n,
            spacing_mm: mm_per_px,
            axes: [Vec::new(), Vec::new()],
            power: crate::fft::power_spectrum_2d(&img, n),
            samples: Vec::new(),
        }
    }

    #[test]
    fn the_comb_of_irregular_drafts_is_their_repeat() {
        // A 6 × 3 draft whose columns differ (its warp axis has peaks at f/6, f/3, f/2) and a
        // 4 × 4 basket of 2 × 2 blocks: the comb is the yarn frequency over the repeat.
        let drafts: [Vec<Vec<u8>>; 2] = [
            vec![
                vec![0, 0, 1, 1, 0, 0],
                vec![0, 1, 0, 0, 1, 0],
                vec![1, 0, 0, 0, 0, 1],
            ],
            vec![
                vec![1, 1, 0, 0],
                vec![1, 1, 0, 0],
                vec![0, 0, 1, 1],
                vec![0, 0, 1, 1],
            ],
        ];
        for draft in &drafts {
            let period = [7.0, 9.0];
            let photo = flat_render_draft(draft, period);
            let comb = repeat_comb(&marginals(&photo, 0.05)).expect("a comb");
            let (ends, picks) = (draft[0].len(), draft.len());
            // The render's yarns `period` pixels of 0.05 mm apart.
            let truth = period.map(|p| MM_PER_INCH / (p * 0.05));
            let d = comb.densities(ends, picks);
            for a in 0..2 {
                assert!(
                    (d[a] / truth[a] - 1.0).abs() < 0.01,
                    "{draft:?}: axis {a} {} against {}",
                    d[a],
                    truth[a]
                );
            }
        }
    }

    #[test]
    fn a_photo_without_a_weave_has_no_comb() {
        let side = 256u32;
        let mut state = 12345u64;
        let rgb: Vec<[f32; 3]> = (0..side * side)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let v = (state >> 40) as f32 / (1u64 << 24) as f32;
                [v; 3]
            })
            .collect();
        let photo = crate::Photo::from_linear(side, rgb);
        assert!(repeat_comb(&marginals(&photo, 0.05)).is_none());
    }

    #[test]
    fn an_alias_counts_for_its_harmonic() {
        // 8·35 = 280 lies past the band (256 bins) and folds to 512 − 280 = 232; 3·35 stays
        // direct; half-way between two multiples is as far as a peak can be.
        assert!(phase_error(232.0, 35.0, 512.0).abs() < 1e-9);
        assert!(phase_error(105.0, 35.0, 512.0).abs() < 1e-9);
        assert!((phase_error(52.5, 35.0, 512.0).abs() - 0.5).abs() < 1e-9);
    }
}
