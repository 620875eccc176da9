//! Deterministic noise for the yarn imperfections (the paper's Eqs. 5 and 7).
//!
//! `R` is the Tiny Encryption Algorithm used as a hash (as the paper suggests), `P` a 1-D
//! gradient (Perlin) noise whose lattice gradients come from the same hash. Everything is a
//! pure function of integers, so renders are bit-identical across threads and runs.

use crate::pattern::CellInfo;

/// TEA rounds. Zafar et al. (2010, "GPU random numbers via the tiny encryption algorithm")
/// found 8 rounds enough for image synthesis; more cost render time where yarns are finer
/// than a pixel (every sample is a new segment).
const TEA_ROUNDS: u32 = 8;

/// Tiny Encryption Algorithm on a 64-bit block with a fixed key: a fast, well-mixed hash.
/// A `const fn`, so that tables of its values ([`LEVEL_RANDOM`]) are built at compile time.
#[inline]
pub const fn tea(mut v0: u32, mut v1: u32) -> (u32, u32) {
    const KEY: [u32; 4] = [0xa341_316c, 0xc801_3ea4, 0xad90_777d, 0x7e95_761e];
    let mut sum: u32 = 0;
    let mut round = 0;
    while round < TEA_ROUNDS {
        sum = sum.wrapping_add(0x9e37_79b9);
        v0 = v0.wrapping_add(
            (v1 << 4).wrapping_add(KEY[0]) ^ v1.wrapping_add(sum) ^ (v1 >> 5).wrapping_add(KEY[1]),
        );
        v1 = v1.wrapping_add(
            (v0 << 4).wrapping_add(KEY[2]) ^ v0.wrapping_add(sum) ^ (v0 >> 5).wrapping_add(KEY[3]),
        );
        round += 1;
    }
    (v0, v1)
}

/// `R(seed)`: a uniform number in (0, 1] (never 0, so `-ln R` is finite).
#[inline]
pub const fn unit_random(seed: u64) -> f64 {
    let (a, _) = tea(seed as u32, (seed >> 32) as u32);
    (a as f64 + 1.0) / 4_294_967_296.0
}

/// SplitMix64 finaliser (Steele et al. 2014): a cheap 64-bit mixing hash.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Quintic fade of improved Perlin noise: C2 between lattice cells.
#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// 1-D Perlin gradient noise with values in [-0.5, 0.5]; zero at every integer (a trap
/// docs/model.md describes), so callers evaluate it at non-integer arguments.
pub fn perlin_1d(x: f64, salt: u32) -> f64 {
    let i0 = crate::real::floor_i64(x);
    let f = x - i0 as f64;
    let grad = |i: i64| -> f64 {
        let (h, _) = tea(
            i as u32,
            ((i >> 32) as u32) ^ salt.wrapping_mul(0x27d4_eb2d),
        );
        (h as f64 / 4_294_967_295.0) * 2.0 - 1.0
    };
    let g0 = grad(i0) * f;
    let g1 = grad(i0 + 1) * (f - 1.0);
    let s = fade(f);
    g0 + s * (g1 - g0)
}

/// Scale C of Eq. 7.
pub const PERLIN_SCALE: f64 = 100.0;
/// Step along a yarn between the Perlin arguments of consecutive floats: the golden ratio
/// conjugate / 100, irrational so that P is never sampled at its zeros. Small, because R is
/// seeded by ⌊C·P⌋ with C = 100: C·P then moves by well under one integer per float, so runs
/// of neighbouring floats share R (measured neighbour correlation 0.70, against 0.011 for the
/// earlier per-segment seeding) while floats a few lattice cells apart are independent.
const FLOAT_STEP: f64 = 0.618_033_988_749_895 / 100.0;
/// The step the per-segment seeding used (kept for the before/after measurement).
#[cfg(test)]
const OLD_FLOAT_STEP: f64 = 0.618_033_988_749_895;
/// Offset between the Perlin arguments of neighbouring yarns (decorrelates them).
const YARN_STEP: f64 = 37.414_213_562_373_1;

/// `R(⌊C·P(x)⌋)` of Eq. 7 for the float at Perlin argument `x` of yarn system `kind`.
///
/// As in the paper, R is seeded by the integer part of `C·P` alone (with the yarn system as
/// salt, since P runs on warp and weft separately): floats whose `C·P` fall in the same integer
/// share their value, which makes the heightfield variation coherent along a yarn. Mixing the
/// segment key in (as an earlier version did) made U_n independent per float.
fn normal_random(x: f64, kind: crate::pattern::YarnKind) -> f64 {
    let salt = kind.index() as u32 + 1;
    let p = perlin_1d(x, salt);
    let level = crate::real::floor_i64(PERLIN_SCALE * p);
    let i = level + LEVELS_BELOW;
    if (0..LEVEL_COUNT as i64).contains(&i) {
        LEVEL_RANDOM[kind.index()][i as usize]
    } else {
        level_random(level, salt)
    }
}

/// `R` of one integer level `⌊C·P⌋` of yarn system `salt` (1: warp, 2: weft).
const fn level_random(level: i64, salt: u32) -> f64 {
    unit_random(level as u64 ^ ((salt as u64) << 40) ^ 0x5eed_0000_0000_0001)
}

/// Levels below zero in [`LEVEL_RANDOM`]: |P| ≤ 1/2, so ⌊C·P⌋ lies in [−C/2, C/2].
const LEVELS_BELOW: i64 = PERLIN_SCALE as i64 / 2;
/// Number of levels ⌊C·P⌋ can take.
const LEVEL_COUNT: usize = PERLIN_SCALE as usize + 1;

/// [`level_random`] of every level each yarn system can reach, at compile time: one of the
/// four hashes of a segment's noise becomes a table read, with the same bits
/// (`level_table_is_the_hash`).
const LEVEL_RANDOM: [[f64; LEVEL_COUNT]; 2] = {
    let mut t = [[0.0; LEVEL_COUNT]; 2];
    let mut k = 0;
    while k < 2 {
        let mut i = 0;
        while i < LEVEL_COUNT {
            t[k][i] = level_random(i as i64 - LEVELS_BELOW, k as u32 + 1);
            i += 1;
        }
        k += 1;
    }
    t
};

/// The per-segment noise of one yarn float.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentNoise {
    /// `R(C·P(ξ))` of Eq. 7, in (0, 1]: the heightfield factor is `β − 0.1Q + 0.15Q·r`.
    pub normal_random: f64,
    /// `U_s(ξ)` of Eq. 5: unit-mean exponential; exactly 1 when Q = 0.
    pub specular_scale: f64,
}

impl SegmentNoise {
    pub const NONE: SegmentNoise = SegmentNoise {
        normal_random: 1.0,
        specular_scale: 1.0,
    };

    /// The noise of the segment `cell` belongs to, at noise level `q` (0..=10).
    pub fn of(cell: &CellInfo, q: u32) -> Self {
        if q == 0 {
            return Self::NONE;
        }
        // P runs along each yarn, separately for warp and weft (the kind salts the lattice).
        let x = 0.5 + cell.float_start as f64 * FLOAT_STEP + cell.yarn as f64 * YARN_STEP;
        let normal_random = normal_random(x, cell.top);
        // Seed of Eq. 5: segment key combined with Q (mixed as a pair, not multiplied, so
        // that (segment 2, Q 3) and (segment 3, Q 2) stay independent); TEA then hashes it.
        let spec_seed = cell.segment_key() ^ splitmix64(q as u64);
        let specular_scale = -unit_random(spec_seed).ln();
        Self {
            normal_random,
            specular_scale,
        }
    }

    /// The heightfield factor `k = β·U_n(ξ) = β − 0.1Q + 0.15Q·R(C·P(ξ))` of Eqs. 6–7.
    /// Written without the division by β, so β = 0 is fine; it may be ≤ 0 for small β.
    pub fn heightfield_factor<R: crate::real::Real>(&self, beta: R, q: u32) -> R {
        let q = q as f64;
        beta + R::cst(-0.1 * q + 0.15 * q * self.normal_random)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pattern::{CellInfo, YarnKind};

    fn cell(yarn: i64, float_start: i64) -> CellInfo {
        CellInfo {
            top: YarnKind::Warp,
            yarn,
            float_start,
            float_len: 3,
        }
    }

    #[test]
    fn tea_matches_reference_vector() {
        // Same key and rounds through an independent straight-line implementation.
        let (mut v0, mut v1) = (1u32, 2u32);
        let k = [0xa341_316cu32, 0xc801_3ea4, 0xad90_777d, 0x7e95_761e];
        let mut sum = 0u32;
        for _ in 0..8 {
            sum = sum.wrapping_add(0x9e3779b9);
            v0 = v0.wrapping_add(
                ((v1 << 4).wrapping_add(k[0]))
                    ^ (v1.wrapping_add(sum))
                    ^ ((v1 >> 5).wrapping_add(k[1])),
            );
            v1 = v1.wrapping_add(
                ((v0 << 4).wrapping_add(k[2]))
                    ^ (v0.wrapping_add(sum))
                    ^ ((v0 >> 5).wrapping_add(k[3])),
            );
        }
        assert_eq!(tea(1, 2), (v0, v1));
        assert_ne!(tea(1, 2), tea(2, 1));
    }

    #[test]
    fn level_table_is_the_hash() {
        for k in 0..2 {
            for i in 0..LEVEL_COUNT {
                let level = i as i64 - LEVELS_BELOW;
                let direct =
                    unit_random(level as u64 ^ ((k as u64 + 1) << 40) ^ 0x5eed_0000_0000_0001);
                assert_eq!(LEVEL_RANDOM[k][i].to_bits(), direct.to_bits());
            }
        }
        // Every level P reaches is in the table.
        for i in 0..100_000 {
            let p = perlin_1d(i as f64 * 0.0137 + 0.5, 1 + i % 2);
            let level = (PERLIN_SCALE * p).floor() as i64;
            assert!((-LEVELS_BELOW..=LEVELS_BELOW).contains(&level), "{p}");
        }
    }

    #[test]
    fn unit_random_is_uniform_in_open_closed_unit_interval() {
        let n = 100_000;
        let mut bins = [0usize; 10];
        let mut mean_exp = 0.0;
        for i in 0..n {
            let r = unit_random(i as u64);
            assert!(r > 0.0 && r <= 1.0);
            bins[((r * 10.0) as usize).min(9)] += 1;
            mean_exp += -r.ln();
        }
        for b in bins {
            assert!((b as f64 / n as f64 - 0.1).abs() < 0.005, "{bins:?}");
        }
        // U_s = −ln R has unit mean (Eq. 5).
        assert!((mean_exp / n as f64 - 1.0).abs() < 0.02);
    }

    #[test]
    fn perlin_is_zero_at_integers_and_bounded() {
        for i in -5..5 {
            assert_eq!(perlin_1d(i as f64, 1), 0.0);
        }
        let mut nonzero = 0;
        for i in 0..1000 {
            let v = perlin_1d(i as f64 * 0.37 + 0.5, 1);
            assert!(v.abs() <= 0.5);
            if v.abs() > 1e-3 {
                nonzero += 1;
            }
        }
        assert!(nonzero > 900);
        // Continuity: small steps give small changes.
        let a = perlin_1d(3.3, 2);
        let b = perlin_1d(3.3 + 1e-6, 2);
        assert!((a - b).abs() < 1e-5);
    }

    #[test]
    fn zero_noise_level_means_no_noise() {
        let n = SegmentNoise::of(&cell(3, 7), 0);
        assert_eq!(n, SegmentNoise::NONE);
        assert_eq!(n.heightfield_factor(0.8f64, 0), 0.8);
    }

    #[test]
    fn noise_varies_by_segment_and_level() {
        let a = SegmentNoise::of(&cell(3, 7), 5);
        let b = SegmentNoise::of(&cell(3, 10), 5);
        let c = SegmentNoise::of(&cell(3, 7), 6);
        assert_ne!(a.specular_scale, b.specular_scale);
        assert_ne!(a.specular_scale, c.specular_scale);
        assert_eq!(a, SegmentNoise::of(&cell(3, 7), 5));
        // Eq. 7 range: k ∈ [β − 0.1Q, β + 0.05Q].
        for q in 1..=10 {
            for y in 0..50 {
                let n = SegmentNoise::of(&cell(y, y * 3 - 20), q);
                let k = n.heightfield_factor(1.0f64, q);
                assert!(k >= 1.0 - 0.1 * q as f64 - 1e-12 && k <= 1.0 + 0.05 * q as f64 + 1e-12);
                assert!(n.specular_scale.is_finite() && n.specular_scale >= 0.0);
            }
        }
    }

    #[test]
    fn specular_noise_has_unit_mean_over_segments() {
        let n = 20_000;
        let m: f64 = (0..n)
            .map(|i| SegmentNoise::of(&cell(i % 97, i / 97 * 4), 7).specular_scale)
            .sum::<f64>()
            / n as f64;
        assert!((m - 1.0).abs() < 0.03, "{m}");
    }

    fn correlation(pairs: &[(f64, f64)]) -> f64 {
        let n = pairs.len() as f64;
        let ma = pairs.iter().map(|p| p.0).sum::<f64>() / n;
        let mb = pairs.iter().map(|p| p.1).sum::<f64>() / n;
        let cov = pairs.iter().map(|p| (p.0 - ma) * (p.1 - mb)).sum::<f64>() / n;
        let va = pairs.iter().map(|p| (p.0 - ma).powi(2)).sum::<f64>() / n;
        let vb = pairs.iter().map(|p| (p.1 - mb).powi(2)).sum::<f64>() / n;
        cov / (va * vb).sqrt()
    }

    /// The seeding before it followed the paper: ⌊C·P⌋ mixed with the unique segment key.
    fn per_segment_normal_random(c: &CellInfo) -> f64 {
        let x = 0.5 + c.float_start as f64 * OLD_FLOAT_STEP + c.yarn as f64 * YARN_STEP;
        let p = perlin_1d(x, c.top.index() as u32 + 1);
        let seed = (PERLIN_SCALE * p).floor() as i64 as u64 ^ (c.segment_key() << 1);
        unit_random(seed ^ 0x5eed_0000_0000_0001)
    }

    #[test]
    fn normal_noise_is_coherent_along_a_yarn() {
        let pairs = |f: &dyn Fn(&CellInfo) -> f64, dy: i64, df: i64| -> Vec<(f64, f64)> {
            (0..40_000)
                .map(|i| (cell(i % 200, i / 200), cell(i % 200 + dy, i / 200 + df)))
                .map(|(a, b)| (f(&a), f(&b)))
                .collect()
        };
        let now = |c: &CellInfo| SegmentNoise::of(c, 5).normal_random;
        // Consecutive floats of one yarn (Eq. 7 seeds R with ⌊C·P⌋ alone).
        let along = correlation(&pairs(&now, 0, 1));
        let before = correlation(&pairs(&per_segment_normal_random, 0, 1));
        assert!(along > 0.5, "neighbour correlation {along}");
        assert!(before.abs() < 0.05, "per-segment seeding {before}");
        // Neighbouring yarns and far floats stay uncorrelated.
        assert!(correlation(&pairs(&now, 1, 0)).abs() < 0.05);
        assert!(correlation(&pairs(&now, 0, 40)).abs() < 0.05);
        println!("U_n neighbour correlation: before {before:.3}, now {along:.3}");
    }
}
