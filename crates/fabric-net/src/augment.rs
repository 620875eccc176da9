//! What a phone does to a photo, applied on the fly to training views (docs/net.md lists
//! each degradation and its range). Both views of a sample get the same draw, since they
//! are cut from one photo. Images are linear RGB, CHW, square.

use fabric_data::image_io::{decode, encode, jpeg_round_trip, Rgb8};
use fabric_data::rng::Rng;
use fabric_model::scene::Encoding;

/// Ranges of the degradations (the defaults are the documented training ranges).
#[derive(Clone, Debug, PartialEq)]
pub struct Degradation {
    /// In-plane rotation of the sample, ± degrees.
    pub rotation_deg: f64,
    /// Scale (camera distance) change, ± fraction.
    pub scale: f64,
    /// Exposure error, ± stops.
    pub exposure_stops: f64,
    /// White-balance error per channel, ± fraction.
    pub white_balance: f64,
    /// Largest defocus blur σ in crop pixels (the whole view gets a quarter).
    pub blur_px: f64,
    /// Largest shot-noise gain a (variance a·x) and read-noise σ.
    pub shot_noise: f64,
    pub read_noise: f64,
    /// JPEG quality range; applied to half of the samples.
    pub jpeg_quality: (u8, u8),
    /// Largest linear value of the random background colour; applied to half of the samples.
    pub background: f64,
}

impl Default for Degradation {
    fn default() -> Self {
        Self {
            rotation_deg: 4.0,
            scale: 0.04,
            exposure_stops: 1.0,
            white_balance: 0.10,
            blur_px: 1.2,
            shot_noise: 0.002,
            read_noise: 0.005,
            jpeg_quality: (50, 95),
            background: 0.6,
        }
    }
}

/// One sample's draw of every degradation.
#[derive(Clone, Debug)]
pub struct Draw {
    pub rotation_rad: f64,
    /// > 1 zooms in (the fabric looks coarser).
    pub scale: f64,
    gain: [f32; 3],
    blur: f64,
    shot: f32,
    read: f32,
    jpeg: Option<u8>,
    background: Option<[f32; 3]>,
}

impl Degradation {
    pub fn draw(&self, rng: &mut Rng) -> Draw {
        let mut u = |a: f64, b: f64| a + (b - a) * rng.uniform();
        let rotation_rad = u(-self.rotation_deg, self.rotation_deg).to_radians();
        let scale = 1.0 + u(-self.scale, self.scale);
        let exposure = 2f64.powf(u(-self.exposure_stops, self.exposure_stops));
        let gain =
            [0; 3].map(|_| (exposure * (1.0 + u(-self.white_balance, self.white_balance))) as f32);
        let blur = if u(0.0, 1.0) < 0.5 {
            u(0.0, self.blur_px)
        } else {
            0.0
        };
        let shot = u(0.0, self.shot_noise) as f32;
        let read = u(0.0, self.read_noise) as f32;
        let (q0, q1) = self.jpeg_quality;
        let jpeg = (u(0.0, 1.0) < 0.5).then(|| u(q0 as f64, q1 as f64).round() as u8);
        let background =
            (u(0.0, 1.0) < 0.5).then(|| [0; 3].map(|_| u(0.0, self.background) as f32));
        Draw {
            rotation_rad,
            scale,
            gain,
            blur,
            shot,
            read,
            jpeg,
            background,
        }
    }
}

/// Bilinear resample of a CHW image rotated by `angle` and scaled by `scale` about its
/// centre; `edge` says what lies outside: `None` clamps (the crop is inside a larger
/// fabric), `Some(mask)` marks those pixels as background in `mask`.
fn warp(img: &[f32], side: usize, angle: f64, scale: f64, mask: Option<&mut Vec<f32>>) -> Vec<f32> {
    let n = side * side;
    let mut out = vec![0.0f32; 3 * n];
    let (s, c) = (angle.sin() / scale, angle.cos() / scale);
    let mid = side as f64 / 2.0;
    let src_mask = mask.as_ref().map(|m| m.to_vec());
    let mut new_mask = src_mask.as_ref().map(|_| vec![0.0f32; n]);
    for y in 0..side {
        for x in 0..side {
            let (dx, dy) = (x as f64 + 0.5 - mid, y as f64 + 0.5 - mid);
            let sx = c * dx - s * dy + mid - 0.5;
            let sy = s * dx + c * dy + mid - 0.5;
            let inside =
                sx >= 0.0 && sy >= 0.0 && sx <= (side - 1) as f64 && sy <= (side - 1) as f64;
            let sx = sx.clamp(0.0, (side - 1) as f64);
            let sy = sy.clamp(0.0, (side - 1) as f64);
            let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(side - 1), (y0 + 1).min(side - 1));
            let (fx, fy) = ((sx - x0 as f64) as f32, (sy - y0 as f64) as f32);
            let at = |p: &[f32], xx: usize, yy: usize| p[yy * side + xx];
            let bil = |p: &[f32]| {
                let a = at(p, x0, y0) * (1.0 - fx) + at(p, x1, y0) * fx;
                let b = at(p, x0, y1) * (1.0 - fx) + at(p, x1, y1) * fx;
                a * (1.0 - fy) + b * fy
            };
            for ch in 0..3 {
                out[ch * n + y * side + x] = bil(&img[ch * n..(ch + 1) * n]);
            }
            if let (Some(m), Some(src)) = (new_mask.as_mut(), src_mask.as_ref()) {
                m[y * side + x] = if inside { bil(src) } else { 0.0 };
            }
        }
    }
    if let (Some(m), Some(nm)) = (mask, new_mask) {
        *m = nm;
    }
    out
}

/// Separable Gaussian blur of σ pixels (clamped edges).
fn blur(img: &mut [f32], side: usize, sigma: f64) {
    if sigma < 0.2 {
        return;
    }
    let r = (2.5 * sigma).ceil() as isize;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    let n = side * side;
    let mut tmp = vec![0.0f32; n];
    for ch in 0..3 {
        let p = &mut img[ch * n..(ch + 1) * n];
        for pass in 0..2 {
            for y in 0..side {
                for x in 0..side {
                    let mut acc = 0.0;
                    for (i, w) in k.iter().enumerate() {
                        let o = i as isize - r;
                        let (xx, yy) = if pass == 0 {
                            ((x as isize + o).clamp(0, side as isize - 1) as usize, y)
                        } else {
                            (x, (y as isize + o).clamp(0, side as isize - 1) as usize)
                        };
                        acc += w * p[yy * side + xx];
                    }
                    tmp[y * side + x] = acc;
                }
            }
            p.copy_from_slice(&tmp);
        }
    }
}

/// Gaussian noise from two uniforms (Box–Muller).
fn gauss(rng: &mut Rng) -> f32 {
    let u1 = rng.uniform().max(1e-12);
    let u2 = rng.uniform();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

impl Draw {
    /// Degrade one view in place. `mask`: fabric coverage (1) vs background (0), for the
    /// whole view; `None` for the crop. `blur_scale` scales the blur (views differ in
    /// resolution).
    pub fn apply(
        &self,
        img: &mut Vec<f32>,
        side: usize,
        mask: Option<&[f32]>,
        blur_scale: f64,
        rng: &mut Rng,
    ) {
        let n = side * side;
        let mut m = mask.map(|m| m.to_vec());
        *img = warp(img, side, self.rotation_rad, self.scale, m.as_mut());
        if let (Some(bg), Some(m)) = (self.background, m.as_ref()) {
            for ch in 0..3 {
                for i in 0..n {
                    let a = m[i].clamp(0.0, 1.0);
                    let v = &mut img[ch * n + i];
                    *v = *v * a + bg[ch] * (1.0 - a);
                }
            }
        }
        blur(img, side, self.blur * blur_scale);
        for ch in 0..3 {
            for v in &mut img[ch * n..(ch + 1) * n] {
                let x = (*v * self.gain[ch]).clamp(0.0, 1.0);
                let sd = (self.shot * x + self.read * self.read).sqrt();
                *v = (x + sd * gauss(rng)).clamp(0.0, 1.0);
            }
        }
        if let Some(q) = self.jpeg {
            // The phone encodes for display: sRGB, 8 bits, then JPEG.
            let mut rgb = Rgb8 {
                width: side as u32,
                height: side as u32,
                data: vec![0; 3 * n],
            };
            for i in 0..n {
                for ch in 0..3 {
                    rgb.data[3 * i + ch] =
                        (encode(img[ch * n + i], Encoding::Srgb) * 255.0).round() as u8;
                }
            }
            let back = jpeg_round_trip(&rgb, q);
            for i in 0..n {
                for ch in 0..3 {
                    img[ch * n + i] = decode(back.data[3 * i + ch] as f32 / 255.0, Encoding::Srgb);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degradations_stay_in_range_and_change_the_image() {
        let side = 32;
        let img: Vec<f32> = (0..3 * side * side)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect();
        let mask = vec![1.0f32; side * side];
        let d = Degradation::default();
        for s in 0..20 {
            let mut rng = Rng::new(s);
            let draw = d.draw(&mut rng);
            assert!(
                draw.rotation_rad.abs() <= 4f64.to_radians() && (draw.scale - 1.0).abs() <= 0.04
            );
            let mut x = img.clone();
            draw.apply(&mut x, side, Some(&mask), 0.25, &mut rng);
            assert!(x.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
            assert_ne!(x, img);
        }
        // Identity warp is exact.
        let same = warp(&img, side, 0.0, 1.0, None);
        assert!(same.iter().zip(&img).all(|(a, b)| (a - b).abs() < 1e-6));
    }
}
