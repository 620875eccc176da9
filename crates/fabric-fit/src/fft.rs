//! A small radix-2 FFT: the spectrum estimator needs one 2-D power spectrum per photo and per
//! candidate, of a power-of-two patch.

use std::f64::consts::PI;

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

/// In-place complex FFT of `re`/`im` (length a power of two).
pub fn fft(re: &mut [f64], im: &mut [f64]) {
    let n = re.len();
    assert!(n.is_power_of_two() && im.len() == n);
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let ang = -2.0 * PI / len as f64;
        let (wr, wi) = (ang.cos(), ang.sin());
        for start in (0..n).step_by(len) {
            let (mut cr, mut ci) = (1.0, 0.0);
            for k in 0..len / 2 {
                let (a, b) = (start + k, start + k + len / 2);
                let tr = re[b] * cr - im[b] * ci;
                let ti = re[b] * ci + im[b] * cr;
                re[b] = re[a] - tr;
                im[b] = im[a] - ti;
                re[a] += tr;
                im[a] += ti;
                let nr = cr * wr - ci * wi;
                ci = cr * wi + ci * wr;
                cr = nr;
            }
        }
        len <<= 1;
    }
}

/// 2-D FFT of a real n×n image (row-major): (re, im), unshifted.
pub fn fft2_real(img: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut re = img.to_vec();
    let mut im = vec![0.0; n * n];
    for r in 0..n {
        fft(&mut re[r * n..(r + 1) * n], &mut im[r * n..(r + 1) * n]);
    }
    let (mut cr, mut ci) = (vec![0.0; n], vec![0.0; n]);
    for c in 0..n {
        for r in 0..n {
            cr[r] = re[r * n + c];
            ci[r] = im[r * n + c];
        }
        fft(&mut cr, &mut ci);
        for r in 0..n {
            re[r * n + c] = cr[r];
            im[r * n + c] = ci[r];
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

    #[test]
    fn matches_the_direct_dft() {
        let n = 16;
        let x: Vec<f64> = (0..n)
            .map(|i| ((i * 7 % 5) as f64).sin() + i as f64 * 0.1)
            .collect();
        let (mut re, mut im) = (x.clone(), vec![0.0; n]);
        fft(&mut re, &mut im);
        for k in 0..n {
            let (mut a, mut b) = (0.0, 0.0);
            for (t, v) in x.iter().enumerate() {
                let ang = -2.0 * PI * (k * t) as f64 / n as f64;
                a += v * ang.cos();
                b += v * ang.sin();
            }
            assert!((a - re[k]).abs() < 1e-9 && (b - im[k]).abs() < 1e-9);
        }
    }
}
