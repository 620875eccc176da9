//! How a fit compares with its photo. Full-resolution SSIM of a weave is a lottery of yarn
//! phase (a photo against itself shifted by a few pixels can score anywhere in [−0.3, 0.8]),
//! so beside plain SSIM we report phase-tolerant measures: SSIM of the downsampled whole view
//! (the large-scale shading), SSIM of the crop after the best shift within one weave repeat,
//! and the correlation of the crops' log band energies (a texture statistic).

use crate::texture::Bands;

/// SSIM constants for values in [0, 1].
const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// Sums of centred squares and products of (a, b) pairs: Σ(a−ā)², Σ(a−ā)(b−b̄), Σ(b−b̄)²
/// (a correlation, a least-squares slope and its explained share).
pub fn centred_moments(pairs: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = pairs.len() as f64;
    let (ma, mb) = pairs
        .iter()
        .fold((0.0, 0.0), |s, p| (s.0 + p.0 / n, s.1 + p.1 / n));
    let (mut saa, mut sab, mut sbb) = (0.0, 0.0, 0.0);
    for &(a, b) in pairs {
        saa += (a - ma) * (a - ma);
        sab += (a - ma) * (b - mb);
        sbb += (b - mb) * (b - mb);
    }
    (saa, sab, sbb)
}

/// Mean SSIM of two w×h images with an 11×11 Gaussian window (σ = 1.5), averaged over the
/// pixels where `mask` is true (all pixels when `None`).
pub fn ssim(a: &[f64], b: &[f64], w: usize, h: usize, mask: Option<&[bool]>) -> f64 {
    SsimReference::new(a, w, h).against(b, mask)
}

/// One image's local statistics under the SSIM window, computed once: comparing many images
/// against one (the shifts of [`best_shift_ssim`]) blurs only the other image each time.
struct SsimReference {
    w: usize,
    h: usize,
    kernel: [f64; 11],
    a: Vec<f64>,
    mean: Vec<f64>,
    square: Vec<f64>,
}

impl SsimReference {
    fn new(a: &[f64], w: usize, h: usize) -> Self {
        let mut kernel = [0.0; 11];
        for (i, k) in kernel.iter_mut().enumerate() {
            let d = i as f64 - 5.0;
            *k = (-d * d / (2.0 * 1.5 * 1.5)).exp();
        }
        let ks: f64 = kernel.iter().sum();
        kernel.iter_mut().for_each(|k| *k /= ks);
        let mut r = SsimReference {
            w,
            h,
            kernel,
            a: a.to_vec(),
            mean: Vec::new(),
            square: Vec::new(),
        };
        r.mean = r.blur(a);
        r.square = r.blur(&product(a, a));
        r
    }

    /// One pass of the separable window along x (step 1) or y (step w), renormalised where
    /// the window leaves the image.
    fn pass(&self, x: &[f64], along_x: bool) -> Vec<f64> {
        let (w, h) = (self.w, self.h);
        let (len, step, lines, line_step) = if along_x { (w, 1, h, w) } else { (h, w, w, 1) };
        // The whole window's weight, summed in the loop's order (the same bits as below).
        let full = self.kernel.iter().fold(0.0, |a, k| a + k);
        let mut out = vec![0.0; w * h];
        for line in 0..lines {
            for pos in 0..len {
                let i = line * line_step + pos * step;
                out[i] = if pos >= 5 && pos + 5 < len {
                    // Inside: every tap, no bounds to check (most of the image).
                    let first = i - 5 * step;
                    let s = self
                        .kernel
                        .iter()
                        .enumerate()
                        .fold(0.0, |s, (j, kv)| s + kv * x[first + j * step]);
                    s / full
                } else {
                    let (mut s, mut ws) = (0.0, 0.0);
                    for (j, kv) in self.kernel.iter().enumerate() {
                        let q = pos as i64 + j as i64 - 5;
                        if q >= 0 && (q as usize) < len {
                            s += kv * x[(i as i64 + (q - pos as i64) * step as i64) as usize];
                            ws += kv;
                        }
                    }
                    s / ws
                };
            }
        }
        out
    }

    fn blur(&self, x: &[f64]) -> Vec<f64> {
        self.pass(&self.pass(x, true), false)
    }

    fn against(&self, b: &[f64], mask: Option<&[bool]>) -> f64 {
        let (ma, saa) = (&self.mean, &self.square);
        let mb = self.blur(b);
        let (sbb, sab) = (self.blur(&product(b, b)), self.blur(&product(&self.a, b)));
        let mut sum = 0.0;
        let mut n = 0usize;
        for i in 0..self.w * self.h {
            if mask.is_some_and(|m| !m[i]) {
                continue;
            }
            let (va, vb, cov) = (
                saa[i] - ma[i] * ma[i],
                sbb[i] - mb[i] * mb[i],
                sab[i] - ma[i] * mb[i],
            );
            sum += ((2.0 * ma[i] * mb[i] + C1) * (2.0 * cov + C2))
                / ((ma[i] * ma[i] + mb[i] * mb[i] + C1) * (va + vb + C2));
            n += 1;
        }
        if n == 0 {
            f64::NAN
        } else {
            sum / n as f64
        }
    }
}

fn product(x: &[f64], y: &[f64]) -> Vec<f64> {
    x.iter().zip(y).map(|(p, q)| p * q).collect()
}

/// Shifts whose SSIM [`best_shift_ssim`] computes: the best-correlated ones. SSIM's
/// structure term is a local correlation, so its best shift is among the shifts that
/// correlate best over the whole overlap; the exhaustive search (625 SSIMs at a reach of
/// 12, 0.25–0.35 s of a 2.5 s fast fit) found the same maximum on the held-out photos
/// (docs/results.md, "Fast in 2 s?").
const SHIFT_CANDIDATES: usize = 16;

/// The best SSIM over integer shifts of `b` against `a` within ±`reach` pixels, on the
/// overlapping part (n×n images): every shift ranked by correlation, SSIM at the
/// [`SHIFT_CANDIDATES`] best.
pub fn best_shift_ssim(a: &[f64], b: &[f64], n: usize, reach: usize) -> f64 {
    use rayon::prelude::*;
    let shifts = Shifts::new(n, reach);
    let a_cut = shifts.cut(a, shifts.reach, shifts.reach);
    let mut ranked: Vec<(f64, usize)> = (0..shifts.count())
        .into_par_iter()
        .map(|k| {
            let (dx, dy) = shifts.offset(k);
            (correlation(&a_cut, &shifts.cut(b, dx, dy)), k)
        })
        .collect();
    // Best first; a NaN (a flat image) ranks last.
    ranked.sort_by(|x, y| y.0.partial_cmp(&x.0).unwrap_or(std::cmp::Ordering::Greater));
    ranked.truncate(SHIFT_CANDIDATES);
    let reference = SsimReference::new(&a_cut, shifts.m, shifts.m);
    ranked
        .par_iter()
        .map(|&(_, k)| {
            let (dx, dy) = shifts.offset(k);
            reference.against(&shifts.cut(b, dx, dy), None)
        })
        .reduce(|| f64::MIN, f64::max)
}

/// The integer shifts within ±`reach` of an n×n image, and the m×m overlap each leaves.
struct Shifts {
    n: usize,
    reach: usize,
    m: usize,
}

impl Shifts {
    fn new(n: usize, reach: usize) -> Self {
        let reach = reach.min(n / 4);
        Shifts {
            n,
            reach,
            m: n - 2 * reach,
        }
    }

    fn count(&self) -> usize {
        (2 * self.reach + 1).pow(2)
    }

    /// The k-th shift's offset of the overlap's corner.
    fn offset(&self, k: usize) -> (usize, usize) {
        let side = 2 * self.reach + 1;
        (k % side, k / side)
    }

    fn cut(&self, x: &[f64], dx: usize, dy: usize) -> Vec<f64> {
        let (n, m) = (self.n, self.m);
        (0..m)
            .flat_map(|y| (0..m).map(move |xx| (xx, y)))
            .map(|(xx, y)| x[(y + dy) * n + xx + dx])
            .collect()
    }
}

/// Pearson correlation of two equally long images (NaN where either is flat).
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let pairs: Vec<(f64, f64)> = a.iter().copied().zip(b.iter().copied()).collect();
    let (saa, sab, sbb) = centred_moments(&pairs);
    sab / (saa * sbb).sqrt()
}

/// Pearson correlation of the log band energies of two n×n images.
pub fn spectrum_correlation(a: &[f64], b: &[f64], n: usize) -> f64 {
    let bands = Bands::new(n);
    let (ea, eb) = (bands.energies(a), bands.energies(b));
    let floor = 1e-12 + 1e-6 * ea.iter().chain(&eb).cloned().fold(0.0, f64::max);
    let la: Vec<f64> = ea.iter().map(|v| (v + floor).ln()).collect();
    let lb: Vec<f64> = eb.iter().map(|v| (v + floor).ln()).collect();
    let k = la.len() as f64;
    let (ma, mb) = (la.iter().sum::<f64>() / k, lb.iter().sum::<f64>() / k);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in la.iter().zip(&lb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return 0.0;
    }
    sab / (saa * sbb).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ssim_is_one_for_equal_images_and_shift_recovers_it() {
        let n = 64;
        let a: Vec<f64> = (0..n * n)
            .map(|i| 0.5 + 0.4 * ((i % n) as f64 * 0.8).sin() * ((i / n) as f64 * 0.5).cos())
            .collect();
        assert!((ssim(&a, &a, n, n, None) - 1.0).abs() < 1e-9);
        // b is a shifted by (3, 2).
        let b: Vec<f64> = (0..n * n)
            .map(|i| {
                let (x, y) = ((i % n) as f64 - 3.0, (i / n) as f64 - 2.0);
                0.5 + 0.4 * (x * 0.8).sin() * (y * 0.5).cos()
            })
            .collect();
        assert!(ssim(&a, &b, n, n, None) < 0.9);
        assert!(best_shift_ssim(&a, &b, n, 4) > 0.999);
        assert!(spectrum_correlation(&a, &b, n) > 0.95);
    }

    /// Every shift's SSIM, the search [`best_shift_ssim`] ranks by correlation.
    fn best_shift_ssim_exhaustive(a: &[f64], b: &[f64], n: usize, reach: usize) -> f64 {
        let shifts = Shifts::new(n, reach);
        let reference = SsimReference::new(
            &shifts.cut(a, shifts.reach, shifts.reach),
            shifts.m,
            shifts.m,
        );
        (0..shifts.count())
            .map(|k| {
                let (dx, dy) = shifts.offset(k);
                reference.against(&shifts.cut(b, dx, dy), None)
            })
            .fold(f64::MIN, f64::max)
    }

    #[test]
    fn the_best_correlated_shifts_hold_the_best_ssim_of_a_noisy_weave() {
        // A twill-like texture (diagonal ridges over a yarn grid) against itself shifted
        // and with other noise, as a render against its photo.
        let n = 128;
        let texture = |x: f64, y: f64| {
            let yarn =
                (x * std::f64::consts::TAU / 5.0).cos() * (y * std::f64::consts::TAU / 5.0).cos();
            let ridge = ((x + y) * std::f64::consts::TAU / 20.0).sin();
            0.45 + 0.2 * yarn + 0.15 * ridge
        };
        let mut state = 12345u64;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.2
        };
        for (sx, sy) in [(3.0, -2.0), (-7.5, 4.0), (11.0, 9.0), (0.0, 0.0)] {
            let a: Vec<f64> = (0..n * n)
                .map(|i| texture((i % n) as f64, (i / n) as f64) + noise())
                .collect();
            let b: Vec<f64> = (0..n * n)
                .map(|i| texture((i % n) as f64 - sx, (i / n) as f64 - sy) + noise())
                .collect();
            let fast = best_shift_ssim(&a, &b, n, 12);
            let all = best_shift_ssim_exhaustive(&a, &b, n, 12);
            assert!(fast <= all + 1e-12);
            assert!(
                (fast - all).abs() < 1e-12,
                "shift ({sx}, {sy}): {fast} against {all}"
            );
        }
    }
}
