//! Translation-invariant texture statistics of the full-resolution crop: the power spectrum of
//! each colour channel, summed over smooth log-polar bands.
//!
//! A photo's yarn phase cannot be matched pixel for pixel, but its power spectrum does not
//! depend on phase. The bands are Gaussian in log-frequency and in orientation, which makes
//! each band's energy exactly the mean squared response of a linear Gabor-like filter (by
//! Parseval): these statistics are the diagonal of the Gram matrix of a fixed log-polar filter
//! bank, computed in the frequency domain, with their derivatives by linearity of the FFT:
//! ∂|F|²/∂θ = 2 Re(F̄ · FFT(∂I/∂θ)). docs/fit.md says why this and not FabricNet's layers.

use crate::fft::fft2_real;
use rayon::prelude::*;

/// Radial bands (geometric, from `F_MIN` bins to Nyquist) and orientations (over 180°).
const RADIAL: usize = 20;
const ORIENT: usize = 6;
const F_MIN: f64 = 2.5;

/// The band weights on an n×n spectrum, sparse.
#[derive(Clone, Debug)]
pub struct Bands {
    pub n: usize,
    /// Per band: (spectrum index, weight).
    pub taps: Vec<Vec<(usize, f64)>>,
    window: Vec<f64>,
}

impl Bands {
    pub fn new(n: usize) -> Self {
        assert!(n.is_power_of_two() && n >= 16);
        let f_max = n as f64 * 0.5;
        let ratio = (f_max / F_MIN).ln() / (RADIAL - 1) as f64;
        let sr = 0.6 * ratio;
        let sa = 0.6 * std::f64::consts::PI / ORIENT as f64;
        let mut taps = vec![Vec::new(); RADIAL * ORIENT];
        for ky in 0..n {
            for kx in 0..n {
                let fx = if kx <= n / 2 {
                    kx as f64
                } else {
                    kx as f64 - n as f64
                };
                let fy = if ky <= n / 2 {
                    ky as f64
                } else {
                    ky as f64 - n as f64
                };
                let f = (fx * fx + fy * fy).sqrt();
                if f < 1.5 {
                    continue; // DC and the window's leakage around it
                }
                let lf = f.ln();
                let ang = fy.atan2(fx).rem_euclid(std::f64::consts::PI);
                for r in 0..RADIAL {
                    let dr = (lf - (F_MIN.ln() + r as f64 * ratio)) / sr;
                    if dr.abs() > 3.0 {
                        continue;
                    }
                    for o in 0..ORIENT {
                        let c = o as f64 * std::f64::consts::PI / ORIENT as f64;
                        let mut da = (ang - c).abs();
                        da = da.min(std::f64::consts::PI - da);
                        let da = da / sa;
                        if da > 3.0 {
                            continue;
                        }
                        let w = (-0.5 * (dr * dr + da * da)).exp();
                        taps[r * ORIENT + o].push((ky * n + kx, w));
                    }
                }
            }
        }
        let window = crate::fft::hann(n);
        Self { n, taps, window }
    }

    pub fn count(&self) -> usize {
        self.taps.len()
    }

    fn windowed(&self, img: &[f64], mean: f64) -> Vec<f64> {
        let n = self.n;
        (0..n * n)
            .map(|k| (img[k] - mean) * self.window[k % n] * self.window[k / n])
            .collect()
    }

    /// The windowed, mean-free spectrum of one channel (n×n, row-major): real and imaginary
    /// parts, unnormalised.
    pub fn spectrum(&self, img: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mean = img.iter().sum::<f64>() / img.len() as f64;
        fft2_real(&self.windowed(img, mean), self.n)
    }

    /// Band cross-energies of two spectra ([`Bands::spectrum`]): Σ w Re(F_a F̄_b) / n²,
    /// so that the energies of a·x + b·y are a²E(x,x) + 2ab E(x,y) + b²E(y,y).
    pub fn cross_energies(&self, a: &(Vec<f64>, Vec<f64>), b: &(Vec<f64>, Vec<f64>)) -> Vec<f64> {
        let norm = 1.0 / (self.n * self.n) as f64;
        self.taps
            .iter()
            .map(|t| {
                t.iter()
                    .map(|&(k, w)| w * (a.0[k] * b.0[k] + a.1[k] * b.1[k]))
                    .sum::<f64>()
                    * norm
            })
            .collect()
    }

    /// Band energies of one channel (n×n, row-major).
    pub fn energies(&self, img: &[f64]) -> Vec<f64> {
        let mean = img.iter().sum::<f64>() / img.len() as f64;
        let (re, im) = fft2_real(&self.windowed(img, mean), self.n);
        let norm = 1.0 / (self.n * self.n) as f64;
        self.taps
            .iter()
            .map(|t| {
                t.iter()
                    .map(|&(k, w)| w * (re[k] * re[k] + im[k] * im[k]))
                    .sum::<f64>()
                    * norm
            })
            .collect()
    }

    /// Band energies and their derivatives: `d[p]` is ∂image/∂θ_p; returns (E, ∂E[b][p]).
    /// An empty `d[p]` is a column the caller fills otherwise: its derivatives are 0.
    pub fn energies_with_jacobian(&self, img: &[f64], d: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
        let n2 = (self.n * self.n) as f64;
        let mean = img.iter().sum::<f64>() / n2;
        let (re, im) = fft2_real(&self.windowed(img, mean), self.n);
        // The mean subtraction is linear too: subtract each derivative's mean.
        let dfs: Vec<(Vec<f64>, Vec<f64>)> = d
            .par_iter()
            .map(|di| {
                if di.is_empty() {
                    return (Vec::new(), Vec::new());
                }
                let m = di.iter().sum::<f64>() / n2;
                fft2_real(&self.windowed(di, m), self.n)
            })
            .collect();
        let norm = 1.0 / n2;
        let e = self
            .taps
            .iter()
            .map(|t| {
                t.iter()
                    .map(|&(k, w)| w * (re[k] * re[k] + im[k] * im[k]))
                    .sum::<f64>()
                    * norm
            })
            .collect();
        // ∂|F_k|²/∂θ_p = 2 Re(F̄_k ∂F_k/∂θ_p), bin-major so that each tap adds one
        // contiguous row of all the columns (the column-major sums were a twentieth of a fit).
        let cols = dfs.len();
        let mut dpow = vec![0.0; n2 as usize * cols];
        for (p, (dr, di)) in dfs.iter().enumerate() {
            if dr.is_empty() {
                continue;
            }
            for k in 0..n2 as usize {
                dpow[k * cols + p] = 2.0 * (re[k] * dr[k] + im[k] * di[k]);
            }
        }
        let de = self
            .taps
            .iter()
            .map(|t| {
                let mut acc = vec![0.0; cols];
                for &(k, w) in t {
                    let row = &dpow[k * cols..(k + 1) * cols];
                    for (a, d) in acc.iter_mut().zip(row) {
                        *a += w * d;
                    }
                }
                acc.iter_mut().for_each(|a| *a *= norm);
                acc
            })
            .collect();
        (e, de)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn energies_are_shift_invariant_and_derivatives_match() {
        let n = 64;
        let img = |shift: usize, a: f64| -> Vec<f64> {
            (0..n * n)
                .map(|k| {
                    let (x, y) = (((k % n) + shift) as f64, (k / n) as f64);
                    (x * 0.7).sin() * a + (y * 0.31 + x * 0.2).cos() * 0.5 + 1.0
                })
                .collect()
        };
        let b = Bands::new(n);
        let (e0, e5) = (b.energies(&img(0, 1.0)), b.energies(&img(5, 1.0)));
        let tot: f64 = e0.iter().sum();
        let diff: f64 = e0.iter().zip(&e5).map(|(a, b)| (a - b).abs()).sum();
        assert!(diff < 0.05 * tot, "{diff} vs {tot}");
        // ∂E/∂a against a central difference.
        let d: Vec<f64> = (0..n * n).map(|k| (((k % n) as f64) * 0.7).sin()).collect();
        let (e, de) = b.energies_with_jacobian(&img(0, 1.0), &[d]);
        let (ep, em) = (
            b.energies(&img(0, 1.0 + 1e-4)),
            b.energies(&img(0, 1.0 - 1e-4)),
        );
        for i in 0..e.len() {
            let fd = (ep[i] - em[i]) / 2e-4;
            assert!(
                (fd - de[i][0]).abs() <= 1e-6 * (1.0 + fd.abs()) + 1e-4 * e[i].abs(),
                "{i}: {fd} {}",
                de[i][0]
            );
        }
    }
}
