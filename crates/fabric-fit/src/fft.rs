//! The 2-D FFT of real images (the texture bands and the density spectrum) and the shared
//! helpers of every power spectrum here: the Hann window and bilinear taps.

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use rustfft::FftPlanner;
use std::collections::HashMap;
use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock};

/// The periodic-centred Hann window of `n` samples (sample centres at i + ½): the taper of
/// every power spectrum here (the texture bands, the density and rotation spectrum).
pub fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / n as f64).cos())
        .collect()
}

/// The four taps of a bilinear sample at the continuous position (x, y) of a w×h grid
/// whose sample centres sit at integers: ((column, row), weight), clamped at the edges.
/// One rule for the photo and for the spectrum's rasters.
pub fn bilinear_taps(x: f64, y: f64, w: usize, h: usize) -> [((usize, usize), f64); 4] {
    let x = x.clamp(0.0, w as f64 - 1.0);
    let y = y.clamp(0.0, h as f64 - 1.0);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    [
        ((x0, y0), (1.0 - fx) * (1.0 - fy)),
        ((x1, y0), fx * (1.0 - fy)),
        ((x0, y1), (1.0 - fx) * fy),
        ((x1, y1), fx * fy),
    ]
}

/// The FFT plans of one size, made once per process: planning costs more than a 128² transform.
struct Plans {
    rows: Arc<dyn RealToComplex<f64>>,
    columns: Arc<dyn rustfft::Fft<f64>>,
}

fn plans(n: usize) -> Arc<Plans> {
    static CACHE: OnceLock<Mutex<HashMap<usize, Arc<Plans>>>> = OnceLock::new();
    let mut cache = CACHE
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    cache
        .entry(n)
        .or_insert_with(|| {
            Arc::new(Plans {
                rows: RealFftPlanner::<f64>::new().plan_fft_forward(n),
                columns: FftPlanner::<f64>::new().plan_fft_forward(n),
            })
        })
        .clone()
}

/// 2-D FFT of a real n×n image (row-major): (re, im), unshifted, every bin.
///
/// `realfft`/`rustfft` (SIMD, real input: the rows' transforms are half-length complex ones)
/// replaced a radix-2 FFT of our own: 4× faster at 128² and 512² (docs/results.md). The
/// columns are transformed for the n/2 + 1 non-negative row frequencies only; the rest follow
/// from a real image's symmetry F(−k) = conj F(k).
pub fn fft2_real(img: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    assert!(n >= 2 && img.len() == n * n);
    let plans = plans(n);
    let h = n / 2 + 1;
    // Rows: n real → h complex, stored column-major (h columns of n) for the second pass.
    let mut columns = vec![Complex::new(0.0, 0.0); h * n];
    let mut row = vec![0.0; n];
    let mut spectrum = plans.rows.make_output_vec();
    let mut scratch = plans.rows.make_scratch_vec();
    for r in 0..n {
        row.copy_from_slice(&img[r * n..(r + 1) * n]);
        plans
            .rows
            .process_with_scratch(&mut row, &mut spectrum, &mut scratch)
            .expect("buffer sizes come from the plan");
        for (kx, v) in spectrum.iter().enumerate() {
            columns[kx * n + r] = *v;
        }
    }
    // Columns: one batched call over all h columns.
    plans.columns.process(&mut columns);
    let (mut re, mut im) = (vec![0.0; n * n], vec![0.0; n * n]);
    for ky in 0..n {
        for kx in 0..n {
            let v = if kx < h {
                columns[kx * n + ky]
            } else {
                columns[(n - kx) * n + (n - ky) % n].conj()
            };
            re[ky * n + kx] = v.re;
            im[ky * n + kx] = v.im;
        }
    }
    (re, im)
}

/// Power spectrum |F|² of a real n×n image (row-major), unshifted: bin (kx, ky) at
/// `ky * n + kx`, negative frequencies in the upper halves.
pub fn power_spectrum_2d(img: &[f64], n: usize) -> Vec<f64> {
    let (re, im) = fft2_real(img, n);
    re.iter().zip(&im).map(|(a, b)| a * a + b * b).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The taps reproduce a linear function inside the grid, sum to 1, and clamp outside.
    #[test]
    fn bilinear_taps_interpolate_linear_functions_and_clamp() {
        let (w, h) = (5usize, 4usize);
        let f = |i: f64, j: f64| 2.0 + 3.0 * i - 0.5 * j;
        for &(x, y) in &[(0.0, 0.0), (1.25, 2.5), (3.999, 0.3), (4.0, 3.0)] {
            let taps = bilinear_taps(x, y, w, h);
            let sum: f64 = taps.iter().map(|t| t.1).sum();
            let v: f64 = taps
                .iter()
                .map(|&((i, j), wt)| wt * f(i as f64, j as f64))
                .sum();
            assert!(
                (sum - 1.0).abs() < 1e-12 && (v - f(x, y)).abs() < 1e-12,
                "({x}, {y})"
            );
        }
        let v: f64 = bilinear_taps(-3.0, 9.0, w, h)
            .iter()
            .map(|&((i, j), wt)| wt * f(i as f64, j as f64))
            .sum();
        assert!((v - f(0.0, 3.0)).abs() < 1e-12);
    }

    /// Symmetric about the centre, zero-free, 1 at the middle of an odd count.
    #[test]
    fn hann_is_symmetric_and_positive() {
        let w = hann(8);
        for i in 0..8 {
            assert!((w[i] - w[7 - i]).abs() < 1e-15 && w[i] > 0.0);
        }
        assert!((hann(9)[4] - 1.0).abs() < 1e-15);
    }

    /// Every bin of the 2-D transform against the direct DFT, on a size that is not a power
    /// of two too.
    #[test]
    fn matches_the_direct_dft() {
        for n in [8usize, 12] {
            let x: Vec<f64> = (0..n * n)
                .map(|i| ((i * 7 % 5) as f64).sin() + (i % n) as f64 * 0.1 - (i / n) as f64 * 0.03)
                .collect();
            let (re, im) = fft2_real(&x, n);
            for ky in 0..n {
                for kx in 0..n {
                    let (mut a, mut b) = (0.0, 0.0);
                    for (t, v) in x.iter().enumerate() {
                        let (tx, ty) = (t % n, t / n);
                        let ang = -2.0 * PI * ((kx * tx + ky * ty) % n) as f64 / n as f64;
                        a += v * ang.cos();
                        b += v * ang.sin();
                    }
                    let k = ky * n + kx;
                    assert!(
                        (a - re[k]).abs() < 1e-9 && (b - im[k]).abs() < 1e-9,
                        "{n}: {kx},{ky}"
                    );
                }
            }
        }
    }
}
