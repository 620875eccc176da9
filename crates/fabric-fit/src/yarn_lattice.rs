//! The photo's yarn lattice in pixels, read from its power spectrum with no model and no
//! scale (docs/fit.md, "The yarn lattice of a flat photo").
//!
//! A woven fabric's spectrum has peaks at the weave repeat's reciprocal lattice:
//! (i·f_x/R, j·f_y/R) for a repeat of R yarns. Which of them is the yarn pitch? The draft's
//! own peaks lie off the axes: a plain weave's checkerboard at (f_x/2, f_y/2), a twill's on
//! its diagonal, a satin's on its step. On the axes, every regular draft (each row and column
//! interlacing alike) has no peak below the yarn frequency itself, where the yarns' own
//! profile repeats: the columns of warps give (f_x, 0), the rows of wefts (0, f_y). So the
//! yarn pitch along x is the first on-axis peak, not the strongest peak of the marginal
//! spectrum (that is as often the repeat or a harmonic, docs/results.md).
//!
//! The estimate: the photo's square cut into tiles at quarter-tile steps (Welch averaging:
//! real yarn peaks are broad and one tile's periodogram is noisy), each Hann-windowed and
//! mean removed; per axis, the energy of a narrow band around the axis (±4°, so a slightly
//! turned photo keeps its peak in the band; at least one bin either side, and no more: at
//! low frequencies two bins reach a satin's off-axis peaks); a frequency's prominence is its
//! band energy over the median of its neighbourhood (×1/1.6 … ×1.6 around it, the peak itself left out), which
//! removes the 1/f shading of real photos; the most prominent frequency, refined by a
//! parabola through the log energies, is the pitch. Prominences below
//! [`MIN_PROMINENCE`] are no lattice.

use crate::photo::{luminance, Photo};
use serde::Serialize;

/// Yarn pitches are looked for between these (photo pixels).
pub const PERIOD_PX: (f64, f64) = (2.5, 64.0);

/// A pitch counts as found where its band holds this many times its neighbourhood's median.
/// Measured on the development photos of docs/results.md: the yarn peaks of resolved weaves
/// score 8–90; axes whose yarns the photo does not resolve score 1.5–4.
pub const MIN_PROMINENCE: f64 = 6.0;

/// The band around each axis, in degrees either side.
const AXIS_BAND_DEG: f64 = 4.0;

/// The yarn pitch along each axis of the photo (x: between warps of an upright fabric, y:
/// between wefts).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct YarnLattice {
    /// Pixels from one yarn to the next, along x and y.
    pub period_px: [f64; 2],
    /// Each pitch's band energy over its neighbourhood's median.
    pub prominence: [f64; 2],
}

impl YarnLattice {
    /// Whether both pitches stand out of their neighbourhoods.
    pub fn found(&self) -> bool {
        self.prominence.iter().all(|&p| p >= MIN_PROMINENCE)
    }
}

/// The yarn lattice of `photo` (its whole square), or `None` for a photo under 64 pixels.
pub fn yarn_lattice(photo: &Photo) -> Option<YarnLattice> {
    welch_of(photo).map(|s| lattice_of(&s))
}

/// The yarn lattice of a mean power spectrum from [`welch_of`].
pub fn lattice_of((power, n): &(Vec<f64>, usize)) -> YarnLattice {
    let x = axis_pitch(power, *n, true);
    let y = axis_pitch(power, *n, false);
    YarnLattice {
        period_px: [x.0, y.0],
        prominence: [x.1, y.1],
    }
}

/// The photo's mean luminance power spectrum over tiles at quarter-tile steps, and the
/// tiles' side n (256, or 512 for photos of 1024 pixels and more; at most half the photo's
/// side); `None` for a photo under 64 pixels.
pub fn welch_of(photo: &Photo) -> Option<(Vec<f64>, usize)> {
    let side = photo.side as usize;
    if side < 64 {
        return None;
    }
    let n = if side >= 1024 { 512 } else { 256 };
    let n = n.min(side.next_power_of_two() / 2);
    let lum: Vec<f64> = photo.rgb.iter().map(|p| luminance(*p) as f64).collect();
    Some((welch_power(&lum, side, n), n))
}

/// The mean periodogram of the n² tiles at quarter-tile steps of a side² image (row-major),
/// each mean-free and Hann-windowed; bin (kx, ky) at `ky * n + kx`.
fn welch_power(img: &[f64], side: usize, n: usize) -> Vec<f64> {
    let hann = crate::fft::hann(n);
    let step = n / 4;
    let starts: Vec<usize> = (0..=(side - n) / step).map(|i| i * step).collect();
    let mut sum = vec![0.0; n * n];
    for &y0 in &starts {
        for &x0 in &starts {
            let mut tile: Vec<f64> = (0..n * n)
                .map(|k| img[(y0 + k / n) * side + x0 + k % n])
                .collect();
            let mean = tile.iter().sum::<f64>() / tile.len() as f64;
            for (k, v) in tile.iter_mut().enumerate() {
                *v = (*v - mean) * hann[k % n] * hann[k / n];
            }
            for (s, p) in sum.iter_mut().zip(crate::fft::power_spectrum_2d(&tile, n)) {
                *s += p;
            }
        }
    }
    sum
}

/// The most prominent on-axis frequency along x (`along_x`) or y: (period in pixels,
/// prominence).
fn axis_pitch(power: &[f64], n: usize, along_x: bool) -> (f64, f64) {
    let band = |k: usize| -> f64 {
        let w = ((k as f64 * AXIS_BAND_DEG.to_radians().tan()).ceil() as usize).max(1);
        (0..=2 * w)
            .map(|o| (o + n - w) % n)
            .map(|o| {
                if along_x {
                    power[o * n + k]
                } else {
                    power[k * n + o]
                }
            })
            .sum()
    };
    let energy: Vec<f64> = (0..n / 2)
        .map(|k| if k == 0 { 0.0 } else { band(k) })
        .collect();
    let k_lo = ((n as f64 / PERIOD_PX.1).ceil() as usize).max(3);
    let k_hi = ((n as f64 / PERIOD_PX.0) as usize).min(n / 2 - 2);
    let prominence = |k: usize| -> f64 {
        let gap = ((k as f64 * 0.1).round() as usize).max(1);
        let lo = ((k as f64 / 1.6) as usize).max(1);
        let hi = ((k as f64 * 1.6) as usize).min(n / 2 - 1);
        let mut around: Vec<f64> = (lo..=hi)
            .filter(|&j| j.abs_diff(k) > gap)
            .map(|j| energy[j])
            .collect();
        if around.is_empty() {
            return 0.0;
        }
        around.sort_by(f64::total_cmp);
        let median = around[around.len() / 2];
        if median > 0.0 {
            energy[k] / median
        } else {
            0.0
        }
    };
    let Some((k, p)) = (k_lo..=k_hi)
        .map(|k| (k, prominence(k)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
    else {
        return (f64::NAN, 0.0);
    };
    // A parabola through the log energies around the peak: a sub-bin frequency.
    let (a, b, c) = (energy[k - 1], energy[k], energy[k + 1]);
    let offset = if a > 0.0 && b > 0.0 && c > 0.0 {
        let (la, lb, lc) = (a.ln(), b.ln(), c.ln());
        let d = la - 2.0 * lb + lc;
        if d < 0.0 {
            (0.5 * (la - lc) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    (n as f64 / (k as f64 + offset), p)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use fabric_model::params::PatternSpec;
    use fabric_model::{render, BuiltinPattern, FabricParams, RenderSettings, Scene};

    /// A flat fabric rendered straight from above, its yarns `period` pixels apart.
    pub(crate) fn flat_render(pattern: BuiltinPattern, period: [f64; 2]) -> Photo {
        render_flat(PatternSpec::Builtin(pattern), period)
    }

    /// [`flat_render`] of any draft (rows = wefts, 1 = warp on top).
    pub(crate) fn flat_render_draft(draft: &[Vec<u8>], period: [f64; 2]) -> Photo {
        render_flat(PatternSpec::Draft(draft.to_vec()), period)
    }

    fn render_flat(pattern: PatternSpec, period: [f64; 2]) -> Photo {
        let side = 384u32;
        let mm_per_px = 0.05;
        let distance = 0.1;
        let fov = 2.0
            * (side as f64 * mm_per_px / 2000.0 / distance)
                .atan()
                .to_degrees();
        let scene = Scene::from_json_str(&format!(
            r#"{{"camera": {{"position": [0, 0, {distance}], "target": [0, 0, 0], "up": [0, 1, 0],
                 "fov_y_deg": {fov}, "width": {side}, "height": {side}}},
                "light": {{"flash_offset": [0.01, 0, 0], "intensity": 0.01}},
                "surface": {{"type": "plane", "center": [0, 0, 0], "normal": [0, 0, 1],
                 "warp_direction": [0, 1, 0], "sample_size_mm": [60, 60]}},
                "image": {{"exposure": 1.0, "clamp": 1.0, "encoding": "linear"}}}}"#
        ))
        .unwrap();
        let mut p = FabricParams::defaults(pattern);
        // Yarns per inch that put `period` pixels between yarns at this scale.
        p.warp.density = 25.4 / (period[0] * mm_per_px);
        p.weft.density = 25.4 / (period[1] * mm_per_px);
        let ps = scene.prepare().unwrap();
        let img = render(&p, &ps, &RenderSettings::full(&ps, 4, 1), None).unwrap();
        Photo::from_linear(side, img.rgb)
    }

    /// Every built-in weave: the pitches are the yarns', not the repeat's (a plain weave's
    /// strongest peak is its checkerboard at half the yarn frequency) nor a harmonic.
    #[test]
    fn the_pitch_is_the_yarns_for_every_builtin_weave() {
        for pattern in BuiltinPattern::ALL {
            let truth = [9.0, 13.0];
            let l = yarn_lattice(&flat_render(pattern, truth)).unwrap();
            for a in 0..2 {
                let rel = l.period_px[a] / truth[a] - 1.0;
                assert!(
                    rel.abs() < 0.04,
                    "{pattern:?} axis {a}: {:?} against {truth:?}",
                    l
                );
            }
            assert!(l.found(), "{pattern:?}: {l:?}");
        }
    }

    /// A photo with no yarns (smooth shading and noise) has no lattice.
    #[test]
    fn no_lattice_in_a_photo_without_yarns() {
        let side = 256u32;
        let mut state = 12345u64;
        let rgb = (0..side * side)
            .map(|k| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let noise = (state >> 40) as f64 / (1u64 << 24) as f64 - 0.5;
                let (x, y) = ((k % side) as f64, (k / side) as f64);
                let v = 0.4 + 0.2 * (x / side as f64) * (y / side as f64) + 0.05 * noise;
                [v as f32; 3]
            })
            .collect();
        let l = yarn_lattice(&Photo::from_linear(side, rgb)).unwrap();
        assert!(!l.found(), "{l:?}");
    }
}
