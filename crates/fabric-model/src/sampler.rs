//! Per-pixel sample sets: a 2-D Hammersley set (i + ½)/n × radical-inverse(i), shifted per
//! pixel by a hashed Cranley–Patterson rotation. Stratified for any spp, and a pure function
//! of (seed, pixel), so renders are the same bytes whatever the thread count.

use crate::noise::splitmix64;

/// Base-2 radical inverse (van der Corput).
#[inline]
fn radical_inverse(i: u32) -> f64 {
    i.reverse_bits() as f64 / 4_294_967_296.0
}

#[inline]
fn unit_from(x: u32) -> f64 {
    x as f64 / 4_294_967_296.0
}

/// The sample set of one output pixel.
#[derive(Clone, Copy, Debug)]
pub struct PixelSampler {
    spp: u32,
    shift: (f64, f64),
}

impl PixelSampler {
    pub fn new(seed: u64, ix: u32, iy: u32, spp: u32) -> Self {
        let h = splitmix64(
            seed ^ (((iy as u64) << 32) | ix as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
        );
        Self {
            spp,
            shift: (unit_from(h as u32), unit_from((h >> 32) as u32)),
        }
    }

    /// Sample `i` (0..spp) as a position in [0, 1)² inside the pixel.
    #[inline]
    pub fn sample(&self, i: u32) -> (f64, f64) {
        let u = ((i as f64 + 0.5) / self.spp as f64 + self.shift.0).fract();
        let v = (radical_inverse(i) + self.shift.1).fract();
        (u, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_stratified_in_both_axes() {
        for spp in [1, 4, 16, 64] {
            let s = PixelSampler::new(3, 10, 20, spp);
            let mut xs = vec![0u32; spp as usize];
            let mut ys = vec![0u32; spp as usize];
            for i in 0..spp {
                let (u, v) = s.sample(i);
                assert!((0.0..1.0).contains(&u) && (0.0..1.0).contains(&v));
                xs[(u * spp as f64) as usize] += 1;
                ys[(v * spp as f64) as usize] += 1;
            }
            // One sample per stratum of width 1/spp (Hammersley shifted modulo 1).
            assert!(xs.iter().all(|&c| c == 1), "{spp}: {xs:?}");
            assert!(ys.iter().all(|&c| c == 1), "{spp}: {ys:?}");
        }
        assert_ne!(
            PixelSampler::new(3, 10, 20, 4).sample(0),
            PixelSampler::new(3, 11, 20, 4).sample(0)
        );
    }
}
