//! What the model leaves in the photo: the residual between the photo and the fit's render,
//! read for the things a procedural weave of two yarn systems on a smooth surface cannot
//! make, each measured against a stated threshold (docs/fit.md, "What the model leaves").
//!
//! - **Shading**: brightness that varies over large parts of the view (wrinkles and folds, a
//!   sample that is not flat or not on the cylinder, light that is not the scene's, a
//!   highlight of another shape than the model's): the RMS
//!   of the log-brightness residual after a blur over a sixteenth of the view.
//! - **Stripes or checks**: a periodic brightness or colour change along one axis of the view
//!   at periods of many yarns (yarns of other colours every few yarns; the model's two
//!   systems have one colour each): the amplitude of the strongest period of the residual's
//!   profile along each axis, and the share of that profile's variance it holds.
//! - **Gaps between yarns**: the photo's darkest pixels in the full-resolution crop far
//!   below the render's (holes between yarns, a dark backing showing through, where the
//!   answer's yarns fill their cells); the fit then tries yarn widths (`crate::gaps`).
//! - **The weave**: the crop's texture spectrum far from the render's, at any brightness
//!   (a weave that is none of the built-ins, or a lattice that was not found).
//!
//! The inputs are the quality stage's views: the whole view area-averaged to a small square
//! (linear RGB, with the mask of the pixels the fabric covers), and the centre crop at the
//! photo's resolution (display luminance).

use serde::Serialize;

/// One thing the residual shows that the model does not make.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Unexplained {
    /// `shading`, `stripes`, `gaps` or `weave`.
    pub what: &'static str,
    /// The measure, in the unit of `threshold`.
    pub measure: f64,
    /// Above (for `weave`: below) this, it is reported.
    pub threshold: f64,
    /// For a person: what was measured and what it may be.
    pub detail: String,
}

/// Large-scale shading: RMS of the blurred log-brightness residual.
pub const SHADING_RMS: f64 = 0.08;
/// Stripes: the strongest period's amplitude (log brightness, RMS) ...
///
/// On the held-out renders without stripes (`scripts/eval-fit.sh`, 20 photos) the largest
/// was 0.007 where the fit agreed with the truth, 0.023 on one that missed it; on striped
/// renders (`scripts/eval-colours.sh`, 12 photos) 0.023 to 0.52. An order on the yarns a
/// weft-faced weave hides shows only where they float: 0.023 to 0.039 at a quarter or a
/// fifth of the cells, which 0.03 missed (docs/results.md, "yarn colour orders").
pub const STRIPE_AMPLITUDE: f64 = 0.015;
/// ... holding at least this share of its profile's variance. A stripe of three or four
/// colours is no sinusoid: its fundamental held 0.15 to 0.29 of the profile's variance on
/// the striped renders that 0.3 missed, where the profiles without stripes spread theirs
/// (below 0.23 on the held-out renders, at amplitudes far under the one above).
pub const STRIPE_SHARE: f64 = 0.12;
/// Gaps: how much further below its median the photo's darkest 2 % go than the render's
/// (fractions of the median). On the 20 held-out renders (yarns filling their cells) the
/// excess is at most 0.06; on renders with gaps, under the full-width answer, 0.03 to 0.5
/// (docs/results.md, "Gaps between yarns"): at 0.25, the gaps stage ran on 4 of 12.
pub const GAP_DEPTH: f64 = 0.1;
/// Weave: the crop's log-spectrum correlation below this.
pub const WEAVE_SPECTRUM_CORRELATION: f64 = 0.8;

/// The whole view: photo and render (linear RGB, `n`² row-major) and the fabric's pixels.
pub struct WholeView<'a> {
    pub n: usize,
    pub photo: &'a [[f32; 3]],
    pub render: &'a [[f32; 3]],
    pub mask: &'a [bool],
}

/// The centre crop: photo and render (display luminance, row-major) and their texture
/// spectra's correlation.
pub struct Crop<'a> {
    pub photo: &'a [f64],
    pub render: &'a [f64],
    pub spectrum_correlation: f64,
}

/// Everything the residual shows above its threshold: shading, stripes (per axis), gaps,
/// weave, in that order.
pub fn unexplained(whole: &WholeView, crop: &Crop) -> Vec<Unexplained> {
    let mut out = Vec::new();
    let log_residual = log_residual(whole);
    if let Some(u) = shading(whole, &log_residual) {
        out.push(u);
    }
    out.extend(stripes(whole, &log_residual));
    if let Some(u) = gaps(crop) {
        out.push(u);
    }
    if crop.spectrum_correlation < WEAVE_SPECTRUM_CORRELATION {
        // Periods in the view beside a texture the render lacks are more likely the photo's
        // own yarns, at a scale the fit did not find, than stripes.
        for u in out.iter_mut().filter(|u| u.what == "stripes") {
            u.detail += " (with the weave finding, more likely the photo's own yarns at a scale the fit did not find)";
        }
        out.push(Unexplained {
            what: "weave",
            measure: crop.spectrum_correlation,
            threshold: WEAVE_SPECTRUM_CORRELATION,
            detail: format!(
                "the crop's texture spectrum correlates only {:.2} with the render's: the weave may be none of the built-ins, or the yarn lattice was not found (check lattice.png)",
                crop.spectrum_correlation
            ),
        });
    }
    out
}

/// ln(photo / render) on the fabric's pixels (`None` elsewhere): per channel, then of the
/// channels' sum (the brightness; a dim channel's log ratio is mostly noise).
fn log_residual(w: &WholeView) -> Vec<Option<[f64; 4]>> {
    const FLOOR: f64 = 1e-3;
    let ratio = |a: f64, b: f64| (a.max(FLOOR) / b.max(FLOOR)).ln();
    (0..w.n * w.n)
        .map(|i| {
            w.mask[i].then(|| {
                let (p, r) = (w.photo[i].map(|v| v as f64), w.render[i].map(|v| v as f64));
                let mut out = [0.0; 4];
                for c in 0..3 {
                    out[c] = ratio(p[c], r[c]);
                }
                out[3] = ratio(p.iter().sum(), r.iter().sum());
                out
            })
        })
        .collect()
}

fn brightness(v: &[f64; 4]) -> f64 {
    v[3]
}

/// The log-brightness residual blurred over a box of a sixteenth of the view (fabric
/// pixels only), its mean removed: RMS.
fn shading(w: &WholeView, r: &[Option<[f64; 4]>]) -> Option<Unexplained> {
    let n = w.n;
    let rad = (n / 32).max(1) as isize;
    let mut blurred = Vec::new();
    for y in 0..n as isize {
        for x in 0..n as isize {
            if r[(y as usize) * n + x as usize].is_none() {
                continue;
            }
            let (mut s, mut k) = (0.0, 0.0);
            for dy in -rad..=rad {
                for dx in -rad..=rad {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx < 0 || yy < 0 || xx >= n as isize || yy >= n as isize {
                        continue;
                    }
                    if let Some(v) = &r[yy as usize * n + xx as usize] {
                        s += brightness(v);
                        k += 1.0;
                    }
                }
            }
            blurred.push(s / k);
        }
    }
    let rms = centred_rms(&blurred)?;
    (rms > SHADING_RMS).then(|| Unexplained {
        what: "shading",
        measure: rms,
        threshold: SHADING_RMS,
        detail: format!(
            "brightness that varies over large parts of the view, {:.0} % RMS, that the model does not make: wrinkles or folds, a sample that is not smooth, light that is not the scene's, or a highlight of another shape",
            rms * 100.0
        ),
    })
}

fn centred_rms(v: &[f64]) -> Option<f64> {
    if v.len() < 4 {
        return None;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    Some((v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt())
}

/// Along each axis of the view, each channel's residual profile (the mean over the
/// fabric's pixels of each column or row): its strongest period of at least three cycles
/// over the profile, where it carries a large share of the profile's variance.
fn stripes(w: &WholeView, r: &[Option<[f64; 4]>]) -> Vec<Unexplained> {
    let n = w.n;
    // Channels the fabric hardly reflects (the green of a red cloth) are left out.
    let level: [f64; 3] = std::array::from_fn(|c| {
        (0..n * n)
            .filter(|&i| w.mask[i])
            .map(|i| w.photo[i][c] as f64)
            .sum::<f64>()
    });
    let top = level.iter().cloned().fold(0.0, f64::max);
    let mut out: Vec<Unexplained> = Vec::new();
    for (axis, name) in [
        (0, "across the view (columns)"),
        (1, "down the view (rows)"),
    ] {
        let mut best: Option<(f64, f64, f64, &str)> = None;
        for (c, colour) in ["red", "green", "blue"].iter().enumerate() {
            if level[c] < 0.1 * top {
                continue;
            }
            let mut profile = Vec::new();
            for a in 0..n {
                let (mut s, mut k) = (0.0, 0.0);
                for b in 0..n {
                    let i = if axis == 0 { b * n + a } else { a * n + b };
                    if let Some(v) = &r[i] {
                        s += v[c];
                        k += 1.0;
                    }
                }
                // Columns (rows) with few fabric pixels say little.
                if k >= 0.25 * n as f64 {
                    profile.push(s / k);
                }
            }
            if let Some((amp, share, period)) = strongest_period(&profile) {
                if best.is_none_or(|b| amp > b.0) {
                    best = Some((amp, share, period, colour));
                }
            }
        }
        if let Some((amp, share, period, colour)) = best {
            if amp > STRIPE_AMPLITUDE && share >= STRIPE_SHARE {
                out.push(Unexplained {
                    what: "stripes",
                    measure: amp,
                    threshold: STRIPE_AMPLITUDE,
                    detail: format!(
                        "a periodic change {name} every {:.1} % of the view ({:.0} % RMS in {colour}, {:.0} % of that profile's variance) that the model does not make: stripes or checks of yarns of other colours",
                        100.0 * period / n as f64,
                        amp * 100.0,
                        share * 100.0
                    ),
                });
            }
        }
    }
    out
}

/// The profile's strongest frequency of at least 3 cycles (its mean and linear trend
/// removed; chosen on the Hann-windowed spectrum, which leaks less): the amplitude (RMS) of
/// the sinusoid fitted at it, its share of the detrended variance, and its period in
/// samples.
fn strongest_period(p: &[f64]) -> Option<(f64, f64, f64)> {
    use std::f64::consts::PI;
    let m = p.len();
    if m < 16 {
        return None;
    }
    let x: Vec<f64> = (0..m).map(|i| i as f64 - (m - 1) as f64 / 2.0).collect();
    let mean = p.iter().sum::<f64>() / m as f64;
    let sxx: f64 = x.iter().map(|v| v * v).sum();
    let slope = x.iter().zip(p).map(|(a, b)| a * (b - mean)).sum::<f64>() / sxx;
    let d: Vec<f64> = (0..m).map(|i| p[i] - mean - slope * x[i]).collect();
    let var = d.iter().map(|v| v * v).sum::<f64>() / m as f64;
    if var <= 1e-18 {
        return None;
    }
    // The sinusoid at k cycles fitted to d, windowed by `w`: (cos, sin) projections.
    let project = |k: usize, w: &dyn Fn(usize) -> f64| -> (f64, f64) {
        (0..m).fold((0.0, 0.0), |(re, im), i| {
            let a = 2.0 * PI * (k * i) as f64 / m as f64;
            (re + d[i] * w(i) * a.cos(), im + d[i] * w(i) * a.sin())
        })
    };
    let hann = |i: usize| 0.5 - 0.5 * (2.0 * PI * i as f64 / (m - 1) as f64).cos();
    let k = (3..m / 2)
        .map(|k| {
            let (re, im) = project(k, &hann);
            (re * re + im * im, k)
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))?
        .1;
    let (re, im) = project(k, &|_| 1.0);
    let (a, b) = (2.0 * re / m as f64, 2.0 * im / m as f64);
    let component = (0.5 * (a * a + b * b)).min(var);
    Some((component.sqrt(), component / var, m as f64 / k as f64))
}

/// How far below its median the photo's darkest 2 % go, against the render's.
/// How far below its median the crop's darkest 2 % lie (a fraction of the median), photo
/// and render: the measure behind "gaps", reported whatever its value.
pub fn gap_depths(c: &Crop) -> Option<[f64; 2]> {
    let depth = |v: &[f64]| -> Option<f64> {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if s.len() < 50 {
            return None;
        }
        s.sort_by(f64::total_cmp);
        let med = s[s.len() / 2];
        let low = s[s.len() / 50];
        (med > 1e-6).then(|| (med - low) / med)
    };
    Some([depth(c.photo)?, depth(c.render)?])
}

fn gaps(c: &Crop) -> Option<Unexplained> {
    let [p, r] = gap_depths(c)?;
    let excess = p - r;
    (excess > GAP_DEPTH).then(|| Unexplained {
        what: "gaps",
        measure: excess,
        threshold: GAP_DEPTH,
        detail: format!(
            "the photo's darkest 2 % of the crop lie {:.0} % below its median, the render's {:.0} %: dark gaps between yarns (holes, a backing showing through) that the render does not have",
            p * 100.0,
            r * 100.0
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 64;

    /// A render: a fine weave-like texture on a gentle cylinder-like falloff, the fabric in
    /// the middle three quarters of the columns.
    fn render() -> (Vec<[f32; 3]>, Vec<bool>) {
        let mut img = Vec::new();
        let mut mask = Vec::new();
        for y in 0..N {
            for x in 0..N {
                let t = 0.4 + 0.05 * ((x * 7 + y * 3) % 5) as f32;
                let fall = 1.0 - 0.3 * ((x as f32 - 32.0) / 32.0).powi(2);
                img.push([t * fall, 0.8 * t * fall, 0.6 * t * fall]);
                mask.push((8..56).contains(&x));
            }
        }
        (img, mask)
    }

    fn crop() -> Vec<f64> {
        (0..N * N)
            .map(|i| 0.5 + 0.1 * ((i * 13 % 7) as f64 / 7.0))
            .collect()
    }

    /// What the residual of `photo` (whole view) and `crop_photo` against the render shows.
    fn found(photo: &[[f32; 3]], crop_photo: &[f64], correlation: f64) -> Vec<Unexplained> {
        let (r, mask) = render();
        let cr = crop();
        let w = WholeView {
            n: N,
            photo,
            render: &r,
            mask: &mask,
        };
        let c = Crop {
            photo: crop_photo,
            render: &cr,
            spectrum_correlation: correlation,
        };
        unexplained(&w, &c)
    }

    fn whats(photo: &[[f32; 3]], crop_photo: &[f64]) -> Vec<&'static str> {
        found(photo, crop_photo, 0.95)
            .into_iter()
            .map(|u| u.what)
            .collect()
    }

    #[test]
    fn the_model_itself_leaves_nothing() {
        let (r, _) = render();
        assert!(whats(&r, &crop()).is_empty());
        // Nor does a photo a little brighter everywhere, or with a little noise.
        let brighter: Vec<[f32; 3]> = r
            .iter()
            .enumerate()
            .map(|(i, p)| p.map(|v| v * (1.1 + 0.02 * ((i * 31 % 11) as f32 / 11.0 - 0.5))))
            .collect();
        assert!(whats(&brighter, &crop()).is_empty());
    }

    #[test]
    fn stripes_are_found_along_their_axis() {
        let (r, _) = render();
        // Weft stripes: the red channel changes every 8 rows.
        let striped: Vec<[f32; 3]> = r
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let y = i / N;
                let s = if (y / 4) % 2 == 0 { 1.25 } else { 0.8 };
                [p[0] * s, p[1], p[2]]
            })
            .collect();
        assert_eq!(whats(&striped, &crop()), vec!["stripes"]);
        let u = found(&striped, &crop(), 0.95);
        assert!(
            u[0].detail.contains("rows") && u[0].detail.contains("red"),
            "{}",
            u[0].detail
        );
    }

    #[test]
    fn large_scale_shading_is_found() {
        let (r, _) = render();
        // A fold: one side of the view a third darker.
        let folded: Vec<[f32; 3]> = r
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let x = (i % N) as f32;
                p.map(|v| v * (0.75 + 0.5 * (x / N as f32)))
            })
            .collect();
        assert_eq!(whats(&folded, &crop()), vec!["shading"]);
    }

    #[test]
    fn dark_gaps_and_a_foreign_weave_are_found() {
        let (r, _) = render();
        let mut holed = crop();
        for (i, v) in holed.iter_mut().enumerate() {
            if i % 16 == 0 {
                *v = 0.05;
            }
        }
        assert_eq!(whats(&r, &holed), vec!["gaps"]);
        let u = found(&r, &crop(), 0.4);
        assert_eq!(u.iter().map(|u| u.what).collect::<Vec<_>>(), vec!["weave"]);
        assert!(u.iter().all(|u| u.measure.is_finite()));
    }
}
